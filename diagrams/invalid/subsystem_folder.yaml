# The subsystem's diagram is a folder, not a file.
gflow: 1
blocks:
  ref:  {type: step}
  ctrl: {type: subsystem, diagram: parts}
wires:
  - ref.y -> ctrl.e
