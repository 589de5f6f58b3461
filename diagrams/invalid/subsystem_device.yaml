# The subsystem's diagram is a device that never ends: refused before reading.
gflow: 1
blocks:
  ref:  {type: step}
  ctrl: {type: subsystem, diagram: /dev/zero}
wires:
  - ref.y -> ctrl.e
