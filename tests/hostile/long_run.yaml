gflow: 1
blocks:
  ref: {type: step}
  g: {type: gain, k: 2.0}
wires:
  - ref -> g
simulation: {stop: 1.0e12, step: 1.0e-9, solver: rk4}
