# 10^12 s at 10^-9 s a step: 10^21 steps, a run that cannot finish.
gflow: 1
simulation: {solver: rk4, stop: 1.0e12, step: 1.0e-9, output_step: 1.0e10}
blocks:
  ref: {type: step}
  gain: {type: gain, k: 2.0}
wires:
  - ref.y -> gain.u
