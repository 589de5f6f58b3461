gflow: 1
blocks:
  ref: {type: step}
  ss: {type: state_space, a: [[.nan]], b: [[1]], c: [[1]], d: [[0]]}
wires: [ref -> ss]
