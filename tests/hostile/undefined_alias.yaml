gflow: 1
name: *nothing
blocks:
  ref: {type: step}
