# yaml-language-server: $schema=../schema/gflow-diagram.schema.json
gflow: 1
name: stick_slip
description: >
  A mass on a spring with dry (Coulomb) friction, let go at x = 1 m: m x'' = -k x - F sign(x').
  m = 1 kg, k = 1 N/m, F = 0.3 N. Each half-cycle swings about the shifted rest point +-F/k
  and loses 2 F/k of amplitude: 1 -> -0.4 (t = pi) -> -0.2 (t = 2 pi), where the spring's
  0.2 N cannot beat the friction's 0.3 N and the mass sticks. The friction's threshold
  (1e-4 m/s) makes it linear below that speed: without it, sign(x') flips at every solver
  stage once the mass sticks, rk45 crawls and the run stops stuck on the switch (error E311;
  docs/blocks.md, coulomb_friction).
simulation:
  stop: 10.0
  solver: rk45
  rtol: 1.0e-6
  atol: 1.0e-9
  output_step: 0.01
blocks:
  friction: {type: coulomb_friction, coulomb: 0.3, threshold: 1.0e-4, doc: "F sign(x'), N"}
  net:      {type: sum, signs: "--", doc: "-k x - F sign(x'), N"}
  inv_mass: {type: gain, k: 1.0, doc: "1/m, 1/kg"}
  vel:      {type: integrator, doc: "x', m/s"}
  pos:      {type: integrator, x0: 1.0, doc: "x, m"}
  spring:   {type: gain, k: 1.0, doc: "k, N/m"}
wires:
  - spring -> net.u1
  - friction -> net.u2
  - net -> inv_mass
  - inv_mass -> vel
  - vel -> pos
  - pos -> spring
  - vel -> friction
log: [pos.y, vel.y, friction.y]
units: {pos.y: m, vel.y: m/s, friction.y: N}
