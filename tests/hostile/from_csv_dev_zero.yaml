gflow: 1
simulation: {stop: 1}
blocks:
  s: {type: from_csv, file: /dev/zero}
