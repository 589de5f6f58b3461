gflow: 1
blocks:
  ref: {type: step}
  g: {type: gain, k: 1e400}
wires:
  - ref -> g
