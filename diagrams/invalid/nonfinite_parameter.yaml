# NaN, infinity and a number past 1.8e308 given as real parameters (a saturation's limit may be inf).
gflow: 1
blocks:
  ref: {type: step}
  g1: {type: gain, k: .nan}
  g2: {type: gain, k: 1.0e400}
  sat: {type: saturation, lower: -.inf, upper: .inf}
  hold: {type: zero_order_hold, sample_time: 0.1, offset: .inf}
wires:
  - ref.y -> g1.u
  - g1.y -> g2.u
  - g2.y -> sat.u
  - sat.y -> hold.u
