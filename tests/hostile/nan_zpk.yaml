gflow: 1
blocks:
  ref: {type: step}
  z: {type: zpk, zeros: [], poles: ['nan+1j', -1], gain: 1}
wires: [ref -> z]
