gflow: 1
blocks:
  ref: {type: step}
  g: {type: gain, k: !!binary aGVsbG8=}
wires:
  - ref -> g
