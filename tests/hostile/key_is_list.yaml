gflow: 1
blocks:
  [a, b]: {type: step}
  ? {x: 1}
  : {type: gain}
