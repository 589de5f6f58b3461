# 'gflow: true' is a boolean, not the format version 1 (although true == 1 in Python).
gflow: true
blocks:
  ref: {type: step}
