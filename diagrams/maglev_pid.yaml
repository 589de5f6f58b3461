# yaml-language-server: $schema=../schema/gflow-diagram.schema.json
gflow: 1
name: maglev_pid
description: >
  Magnetic levitation of an elastic beam, PID loop (seed paper: plant eq. 11, PID eq. 13,
  output limited to +-12 V). The paper prints a pure derivative (Kd s); a simulated PID
  needs a derivative filter, here kd*s/(1 + s/n) with n = 1e4 rad/s, far above the loop's
  bandwidth, so the response is that of the printed controller (see docs/paper.md).
simulation:
  stop: 2.0
  solver: rk23
  rtol: 1.0e-6
  atol: 1.0e-9
  max_step: 1.0e-3
  output_step: 1.0e-3
blocks:
  ref:   {type: step, final: 1.0, t_step: 0.0, doc: "reference displacement"}
  err:   {type: sum, signs: "+-"}
  pid:   {type: pid, kp: 6.55, ki: 149.36, kd: 0.022, n: 10000}
  sat:   {type: saturation, lower: -12.0, upper: 12.0, doc: "the driver's +-12 V supply"}
  beam:  {type: transfer_function, num: [337.5], den: [1.0, 8.1, 5994.0], doc: "Y(s)/V(s), eq. 11",
          hardware: {type: subsystem, diagram: parts/beam_rig_nano.yaml}}
wires:
  - ref.y -> err.u1
  - beam.y -> err.u2
  - err.y -> pid.u
  - pid.y -> sat.u
  - sat.y -> beam.u
log: [ref.y, beam.y, pid.y, sat.y]
units: {ref.y: mm, beam.y: mm, pid.y: V, sat.y: V}
devices:
  nano: {protocol: linx, port: /dev/ttyUSB0, baud: 115200}
# the live panel (gflow panel): the step answered again every second, from a set point the
# +-12 V can hold (the paper's 1 mm needs 17.8 V: the loop would sit at the limit for any gain)
panel:
  window: 1.0
  repeat: 1.0
  controls:
    - {param: pid.kp, range: [0, 20], step: 0.05, label: "Kp"}
    - {param: pid.ki, range: [0, 400], step: 1, label: "Ki"}
    - {param: pid.kd, range: [0, 0.06], step: 0.001, label: "Kd"}
    - {param: ref.final, range: [0, 1], step: 0.01, value: 0.5, label: "set point"}
  scopes:
    - {signals: [ref.y, beam.y], title: beam}
    - {signals: [pid.y, sat.y], title: coil voltage}
