# yaml-language-server: $schema=../schema/gflow-diagram.schema.json
gflow: 1
name: multirate
description: >
  Two rates in one diagram: a sensor sampled every 1 ms (zero-order hold, with an offset of
  0.5 ms), a controller running every 5 ms on the held samples, and a continuous plant in
  between the hits. Steps of the solver end exactly on both rates' sample hits.
simulation:
  stop: 1.0
  solver: rk23
  rtol: 1.0e-6
  atol: 1.0e-9
  output_step: 5.0e-4
blocks:
  ref:    {type: step, final: 1.0, t_step: 0.05}
  sensor: {type: zero_order_hold, sample_time: 1.0e-3, offset: 5.0e-4}
  err:    {type: sum, signs: "+-"}
  ctrl:   {type: pid, kp: 4.0, ki: 20.0, sample_time: 5.0e-3}
  plant:  {type: transfer_function, num: [10.0], den: [1.0, 3.0, 10.0]}
wires:
  - ref -> err.u1
  - sensor -> err.u2
  - err -> ctrl
  - ctrl -> plant
  - plant -> sensor
log: [ref.y, plant.y, sensor.y, ctrl.y]
