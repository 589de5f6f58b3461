# The diagram's name written as a list.
gflow: 1
name: [maglev, pid]
blocks:
  ref: {type: step}
