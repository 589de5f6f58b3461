gflow: 1
simulation: {stop: 1}
blocks:
  i: {type: integrator, x0: 1.0e308}
  g: {type: gain, k: 1.5}
wires: [i -> g, g -> i]
