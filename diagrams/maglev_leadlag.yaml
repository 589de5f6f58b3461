# yaml-language-server: $schema=../schema/gflow-diagram.schema.json
gflow: 1
name: maglev_leadlag
description: >
  The seed paper's lead-lag loop: 11 (s+180)/(s+750) (s+0.001)/(s+0.0001) (eq. 15, as printed)
  on the beam 337.5/(s^2+8.1s+5994), output limited to +-12 V. As printed, kc = 11 leaves the
  closed-loop poles near the plant's (-5.94 +- 82.97j), not at the designed -200 +- 450j,
  and the loop settles near 0.13 over seconds: see docs/paper.md.
simulation:
  stop: 2.0
  solver: rk23
  rtol: 1.0e-6
  atol: 1.0e-9
  max_step: 1.0e-3
  output_step: 1.0e-3
blocks:
  ref:   {type: step, final: 1.0, t_step: 0.0}
  err:   {type: sum, signs: "+-"}
  ctrl:  {type: lead_lag, kc: 11.0, lead_zero: -180.0, lead_pole: -750.0, lag_zero: -0.001, lag_pole: -0.0001}
  sat:   {type: saturation, lower: -12.0, upper: 12.0}
  beam:  {type: transfer_function, num: [337.5], den: [1.0, 8.1, 5994.0],
          hardware: {type: subsystem, diagram: parts/beam_rig_nano.yaml}}
wires:
  - ref -> err.u1
  - beam -> err.u2
  - err -> ctrl
  - ctrl -> sat
  - sat -> beam
log: [ref.y, beam.y, ctrl.y, sat.y]
units: {ref.y: mm, beam.y: mm, ctrl.y: V, sat.y: V}
devices:
  nano: {protocol: linx, port: /dev/ttyUSB0, baud: 115200}
