gflow: 1
blocks:
  1: {type: step}
  2.5: {type: gain, k: 1}
  null: {type: gain, k: 1}
wires: [1 -> 2.5]
