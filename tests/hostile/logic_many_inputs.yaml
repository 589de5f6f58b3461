gflow: 1
blocks:
  ref: {type: step}
  l: {type: logic, n: 1000000000}
wires: [ref -> l.u1]
