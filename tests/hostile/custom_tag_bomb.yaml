gflow: 1
name: !custom &a [x, x]
description: [*a, *a, *a]
blocks:
  ref: {type: step}
