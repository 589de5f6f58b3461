# yaml-language-server: $schema=../schema/gflow-diagram.schema.json
gflow: 1
name: maglev_leadlag_unlimited
description: >
  The seed paper's lead-lag loop without the +-12 V limit, the compensator in the paper's
  time-constant form: kc = 11, tau_lead = 0.00556 s, alpha = 0.24, tau_lag = 1000 s,
  beta = 10 (the printed values; they round the zero/pole form's -180, -750, -0.001, -0.0001).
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
  ctrl:  {type: lead_lag, kc: 11.0, tau_lead: 0.00556, alpha: 0.24, tau_lag: 1000.0, beta: 10.0}
  beam:  {type: transfer_function, num: [337.5], den: [1.0, 8.1, 5994.0]}
wires:
  - ref -> err.u1
  - beam -> err.u2
  - err -> ctrl
  - ctrl -> beam
log: [ref.y, beam.y, ctrl.y]
units: {ref.y: mm, beam.y: mm, ctrl.y: V}
