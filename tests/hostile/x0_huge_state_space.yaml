gflow: 1
simulation: {stop: 1}
blocks:
  ref: {type: step}
  p: {type: state_space, a: [[-10]], b: [[1]], c: [[1]], d: [[0]], x0: [1.0e308]}
wires: [ref -> p]
