gflow: 1
blocks:
  ref: {type: step}
  m: {type: min_max, n: 99999999999999999999999999999999999999999999999999}
wires: [ref -> m.u1]
