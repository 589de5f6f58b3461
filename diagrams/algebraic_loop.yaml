# yaml-language-server: $schema=../schema/gflow-diagram.schema.json
gflow: 1
name: algebraic_loop
description: >
  A gain fed back into a sum, with nothing between them that delays or integrates: an
  algebraic loop, y = k (u - y), so y = k u / (1 + k). gflow solves it at each evaluation by
  Newton's method on the loop's cut signal (algebraic_loops: solve, the default; the run's
  summary names the loop); algebraic_loops: error refuses it instead (E201).
simulation: {stop: 1.0, solver: rk4, step: 1.0e-3, algebraic_loops: solve}
blocks:
  ref: {type: step, t_step: 0.5, final: 2.0}
  err: {type: sum, signs: "+-"}
  k:   {type: gain, k: 4.0}
wires:
  - ref.y -> err.u1
  - err.y -> k.u
  - k.y -> err.u2
