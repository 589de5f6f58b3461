gflow: 1  # err -> gain -> sat -> err: every block on the cycle has direct feedthrough,
simulation: {algebraic_loops: error}  # and the diagram asks for today's error (the default solves the loop)
blocks:
  ref:  {type: step}
  err:  {type: sum, signs: "+-"}
  gain: {type: gain, k: 2.0}
  sat:  {type: saturation, lower: -1.0, upper: 1.0}
wires:
  - ref.y -> err.u1
  - err.y -> gain.u
  - gain.y -> sat.u
  - sat.y -> err.u2
