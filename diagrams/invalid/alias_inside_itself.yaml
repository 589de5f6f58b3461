# An alias inside the list its anchor names: it would repeat itself without end.
gflow: 1
blocks:
  ref: {type: step, doc: &loop [a, *loop]}
