gflow: 1
blocks:
  ref: {type: step}
  g: {type: gain, k: 2001-13-45}
wires:
  - ref -> g
