gflow: 1
name: &n [a, [b, *n]]
blocks:
  ref: {type: step}
