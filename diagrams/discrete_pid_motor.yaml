# yaml-language-server: $schema=../schema/gflow-diagram.schema.json
gflow: 1
name: discrete_pid_motor
description: >
  A discrete PI(D) controller sampled every 10 ms driving a continuous DC-motor speed model
  1/(0.5 s + 1) (rad/s per V), with a 12 V actuator limit: the controller's output is held
  between samples (zero-order hold) while the plant is integrated continuously.
simulation:
  stop: 3.0
  solver: rk45
  rtol: 1.0e-7
  atol: 1.0e-9
  output_step: 1.0e-3
blocks:
  ref:   {type: step, final: 10.0, t_step: 0.1, doc: "speed set point, rad/s"}
  err:   {type: sum, signs: "+-"}
  pid:   {type: pid, kp: 2.0, ki: 8.0, sample_time: 0.01, lower: -12.0, upper: 12.0}
  motor: {type: transfer_function, num: [1.0], den: [0.5, 1.0]}
wires:
  - ref -> err.u1
  - motor -> err.u2
  - err -> pid
  - pid -> motor
log: [ref.y, motor.y, pid.y]
units: {ref.y: rad/s, motor.y: rad/s, pid.y: V}
