# yaml-language-server: $schema=../schema/gflow-diagram.schema.json
gflow: 1
name: mass_spring_damper
description: >
  A mass on a spring with a damper, pushed by a force step: m x'' + b x' + k x = F, built
  from integrators the way a textbook block diagram draws it (x'' = (F - b x' - k x) / m).
  m = 1 kg, b = 0.5 N s/m, k = 4 N/m: wn = 2 rad/s, zeta = 0.125; static deflection F/k.
simulation:
  stop: 20.0
  solver: rk45
  rtol: 1.0e-8
  atol: 1.0e-10
  output_step: 0.01
blocks:
  force:    {type: step, final: 1.0, t_step: 1.0, doc: "F, N"}
  net:      {type: sum, signs: "+--"}
  inv_mass: {type: gain, k: 1.0, doc: "1/m, 1/kg"}
  vel:      {type: integrator, x0: 0.0, doc: "x', m/s"}
  pos:      {type: integrator, x0: 0.0, doc: "x, m"}
  damper:   {type: gain, k: 0.5, doc: "b, N s/m"}
  spring:   {type: gain, k: 4.0, doc: "k, N/m"}
wires:
  - force -> net.u1
  - damper -> net.u2
  - spring -> net.u3
  - net -> inv_mass
  - inv_mass -> vel
  - vel -> pos, damper
  - pos -> spring
log: [force.y, pos.y, vel.y]
units: {force.y: N, pos.y: m, vel.y: m/s}
