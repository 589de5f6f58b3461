gflow: 1
blocks:
  ref: {type: step}
  d: {type: unit_delay, sample_time: 0.1, offset: .inf}
wires: [ref -> d]
