gflow: 1
blocks:
  réf: {type: step}
