gflow: 1
simulation: {stop: 1}
blocks:
  ref: {type: step}
  d: {type: unit_delay, sample_time: 1.0e-320}
wires: [ref -> d]
