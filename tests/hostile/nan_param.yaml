gflow: 1
blocks:
  ref: {type: step}
  g: {type: gain, k: .nan}
wires:
  - ref -> g
