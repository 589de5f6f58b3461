gflow: 1
blocks:
  ref: {type: step}
  g: {type: gain, k: !!set {a, b}}
wires:
  - ref -> g
