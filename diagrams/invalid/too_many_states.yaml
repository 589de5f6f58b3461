# A transport delay keeping 600,000 points of history: 1,200,003 states.
gflow: 1
simulation: {stop: 1.0}
blocks:
  ref: {type: step}
  link: {type: transport_delay, delay: 0.1, buffer_size: 600000}
wires:
  - ref.y -> link.u
