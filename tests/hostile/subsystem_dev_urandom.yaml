gflow: 1
blocks:
  s: {type: subsystem, diagram: /dev/urandom}
