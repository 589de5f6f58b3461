# cafÃ
gflow: 1
blocks:
  ref: {type: step}
  g: {type: gain, k: 2.0}
wires:
  - ref -> g
