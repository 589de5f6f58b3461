# A sample time of 10^-320 s (a denormal float): 10^320 sample hits in one second.
gflow: 1
simulation: {stop: 1.0}
blocks:
  ref: {type: step}
  hold: {type: zero_order_hold, sample_time: 1.0e-320}
wires:
  - ref.y -> hold.u
