# yaml-language-server: $schema=../schema/gflow-diagram.schema.json
gflow: 1
name: maglev_pid_unlimited
description: >
  The seed paper's PID loop without the +-12 V limit: plant 337.5/(s^2+8.1s+5994) (eq. 11),
  PID 6.55 + 149.36/s + 0.022 s (eq. 13) with a derivative filter n = 1e4 rad/s. This linear
  loop is the one whose step response reproduces the paper's simulated PID figures
  (Ts = 0.7765 s with a 1 % band, Mp = 0.116 %); see docs/paper.md.
simulation:
  stop: 2.0
  solver: rk45
  rtol: 1.0e-8
  atol: 1.0e-10
  max_step: 1.0e-3
  output_step: 1.0e-4
blocks:
  ref:   {type: step, final: 1.0, t_step: 0.0}
  err:   {type: sum, signs: "+-"}
  pid:   {type: pid, kp: 6.55, ki: 149.36, kd: 0.022, n: 10000}
  beam:  {type: transfer_function, num: [337.5], den: [1.0, 8.1, 5994.0]}
wires:
  - ref -> err.u1
  - beam -> err.u2
  - err -> pid
  - pid -> beam
log: [ref.y, beam.y, pid.y]
units: {ref.y: mm, beam.y: mm, pid.y: V}
