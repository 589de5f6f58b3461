# A logging grid of 10^-6 s over 1000 s: 10^9 rows of 3 columns.
gflow: 1
simulation: {stop: 1000.0, output_step: 1.0e-6}
blocks:
  ref: {type: step}
  gain: {type: gain, k: 2.0}
wires:
  - ref.y -> gain.u
