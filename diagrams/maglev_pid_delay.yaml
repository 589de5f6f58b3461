# yaml-language-server: $schema=../schema/gflow-diagram.schema.json
gflow: 1
name: maglev_pid_delay
description: >
  How much latency the seed paper's PID loop tolerates: the linear loop of
  maglev_pid_unlimited.yaml with a transport delay between the controller and the coil, as
  a serial link and a driver add. `gflow analyze` gives the undelayed loop a delay margin of
  4.3 ms (phase margin 21.9 deg at 90 rad/s): 3 ms of delay here leaves it stable but ringing,
  and `--set link.delay=0.005` makes it oscillate with a growing amplitude. A LINX round trip
  at 9600 baud takes tens of milliseconds, which is one reason the printed gains do not
  regulate the real rig (docs/paper.md).
simulation:
  stop: 2.0
  solver: rk45
  rtol: 1.0e-8
  atol: 1.0e-10
  max_step: 1.0e-3
  output_step: 1.0e-3
blocks:
  ref:   {type: step, final: 1.0, t_step: 0.0}
  err:   {type: sum, signs: "+-"}
  pid:   {type: pid, kp: 6.55, ki: 149.36, kd: 0.022, n: 10000}
  link:  {type: transport_delay, delay: 0.003, doc: "the latency from the controller to the coil, s"}
  beam:  {type: transfer_function, num: [337.5], den: [1.0, 8.1, 5994.0]}
wires:
  - ref -> err.u1
  - beam -> err.u2
  - err -> pid
  - pid -> link
  - link -> beam
log: [ref.y, beam.y, pid.y, link.y]
units: {ref.y: mm, beam.y: mm, pid.y: V, link.y: V}
