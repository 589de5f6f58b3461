gflow: 1
blocks:
  ref: {type: step}
  d: {type: transport_delay, delay: 0.1, buffer_size: 1000000000}
wires: [ref -> d]
