# 'Billion laughs': each anchor repeats the one before ten times, 10^9 values in all, read as the description.
gflow: 1
blocks:
  ref: {type: step, doc: &a0 [ha, ha, ha, ha, ha, ha, ha, ha, ha, ha]}
  b1: {type: step, doc: &a1 [*a0, *a0, *a0, *a0, *a0, *a0, *a0, *a0, *a0, *a0]}
  b2: {type: step, doc: &a2 [*a1, *a1, *a1, *a1, *a1, *a1, *a1, *a1, *a1, *a1]}
  b3: {type: step, doc: &a3 [*a2, *a2, *a2, *a2, *a2, *a2, *a2, *a2, *a2, *a2]}
  b4: {type: step, doc: &a4 [*a3, *a3, *a3, *a3, *a3, *a3, *a3, *a3, *a3, *a3]}
  b5: {type: step, doc: &a5 [*a4, *a4, *a4, *a4, *a4, *a4, *a4, *a4, *a4, *a4]}
  b6: {type: step, doc: &a6 [*a5, *a5, *a5, *a5, *a5, *a5, *a5, *a5, *a5, *a5]}
  b7: {type: step, doc: &a7 [*a6, *a6, *a6, *a6, *a6, *a6, *a6, *a6, *a6, *a6]}
  b8: {type: step, doc: &a8 [*a7, *a7, *a7, *a7, *a7, *a7, *a7, *a7, *a7, *a7]}
description: *a8
