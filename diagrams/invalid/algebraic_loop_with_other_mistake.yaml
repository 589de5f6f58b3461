# Two independent mistakes, both reported in one run: a misspelt parameter, and an algebraic
# loop err -> kp -> sat -> sensor -> err (the sensor reads sat.y, not plant.y, and a gain has no dynamics).
gflow: 1
simulation: {stop: 1.0, solver: rk4, step: 1.0e-3, algebraic_loops: error}
blocks:
  ref:    {type: step, finall: 1.0}
  err:    {type: sum, signs: "+-"}
  kp:     {type: gain, k: 6.55}
  sat:    {type: saturation, lower: -12.0, upper: 12.0}
  plant:  {type: transfer_function, num: [337.5], den: [1.0, 8.1, 5994.0]}
  sensor: {type: gain, k: 1.0}
wires:
  - ref.y -> err.u1
  - err.y -> kp.u
  - kp.y -> sat.u
  - sat.y -> plant.u
  - sat.y -> sensor.u
  - sensor.y -> err.u2
