# yaml-language-server: $schema=../../schema/gflow-diagram.schema.json
gflow: 1
name: pi_controller
description: >
  A PI controller with its own error junction, as a reusable part: inports r (set point)
  and y (measurement), outport u (command). Used by subsystem_loop.yaml.
blocks:
  r:   {type: inport}
  y:   {type: inport}
  err: {type: sum, signs: "+-"}
  pi:  {type: pid, kp: 1.5, ki: 3.0}
  u:   {type: outport}
wires:
  - r -> err.u1
  - y -> err.u2
  - err -> pi
  - pi -> u
