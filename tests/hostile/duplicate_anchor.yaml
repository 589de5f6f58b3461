gflow: 1
name: &a x
description: &a y
blocks:
  ref: {type: step}
