# yaml-language-server: $schema=../schema/gflow-diagram.schema.json
gflow: 1
name: subsystem_loop
description: >
  A loop whose controller is a subsystem (parts/pi_controller.yaml, like a sub-VI): a PI on a
  first-order plant 2/(s + 1). Inner signals are logged with a slash, the subsystem's own
  ports with a dot.
simulation:
  stop: 8.0
  solver: rk45
  rtol: 1.0e-8
  atol: 1.0e-10
  output_step: 0.01
blocks:
  ref:   {type: step, final: 1.0, t_step: 0.5}
  ctrl:  {type: subsystem, diagram: parts/pi_controller.yaml}
  plant: {type: transfer_function, num: [2.0], den: [1.0, 1.0]}
wires:
  - ref -> ctrl.r
  - plant -> ctrl.y
  - ctrl.u -> plant
log: [ref.y, plant.y, ctrl.u, ctrl/err.y]
