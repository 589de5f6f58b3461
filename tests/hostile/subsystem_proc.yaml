gflow: 1
blocks:
  s: {type: subsystem, diagram: /proc/self/status}
