gflow: 1
blocks:
  ref: {type: step}
  g: {type: gain, k: 2.0}
wires:
  - ref -> g
simulation: {output_step: 1.0e-12}
