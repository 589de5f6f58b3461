gflow: 1
blocks:
  ref: {type: step}
  g: {type: gain, k: -.inf}
wires:
  - ref -> g
