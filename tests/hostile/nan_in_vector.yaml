gflow: 1
blocks:
  ref: {type: step}
  tf: {type: transfer_function, num: [1, .nan], den: [1, .inf, 3]}
wires: [ref -> tf]
