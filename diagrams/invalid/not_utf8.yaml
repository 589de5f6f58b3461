# Saved as Latin-1, not UTF-8: the e-acute of the block's name is the single byte 0xE9.
gflow: 1
blocks:
  réf: {type: step}
  gain: {type: gain, k: 2.0}
wires:
  - réf.y -> gain.u
