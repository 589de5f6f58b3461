gflow: 1
blocks:
  ref: {type: step}
  g: {type: gain, k: 2.0}
wires:
  - ref -> g
simulation: {max_step: 1.0e-320, min_step: 1.0e-321}
