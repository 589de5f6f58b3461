"""Algebraic loops solved: Newton's method on a loop's cut signals, at each evaluation (as Simulink does).

A loop (gflow.loops.AlgebraicLoop: a strongly connected set of direct-feedthrough blocks) is
evaluated in its order from the values v of its cut signals; g(v) is what its blocks then
compute for those signals, and the loop's solution is the v with r(v) = v - g(v) = 0.

- The generated code computes a loop where its blocks stand in the plan's order: the plan's
  walk (gflow.codegen.walk) gives `loop_steps` there, a Step('solve') before the loop's blocks'
  steps; the Python of it (`solve_lines`, for gflow.compile) is a function that evaluates the
  loop's blocks from v (their kernels pasted, or their methods called, as anywhere else),
  passed to SOLVE, after which the blocks are evaluated once more from the solution, so every
  signal of the loop is what its block computes. A block whose output is held in that
  function (a sampled block between its hits) reads its held value there, which may open the
  loop: what is left is ordered or solved anew. The C backend has no Step('solve'): a plan
  with `algebraic_loops` runs in Python (gflow.native says so).
- `gflow analyze` evaluates its operating point through `solve_on_values`; the diagnosis of a
  NaN (gflow.diagnose) reads the cut signals at their last solution (`last_solutions`).
- Newton on r, warm-started from the loop's last solution, to |r| <= TOL (1 + |v|) (the largest
  entries) within MAX_ITERATIONS; a step that does not lower |r| is halved (up to HALVINGS).
  The Jacobian I - dg/dv is exact where every block of the loop is linear with an exact
  `linearize` (its D chained along the loop's order: a linear loop is then one step), by
  forward differences otherwise. A batch (values of shape (B,)) iterates every variant at once,
  with a Jacobian per variant.
- A singular Jacobian, or no solution within the iterations, stops the run: SimulationError
  E320 / E321 naming the loop's blocks, the time and the residual. A loop whose blocks give
  NaN or Inf leaves them to the run's NaN checks (a batch: to the variant's).
- The counts (solves, Newton iterations, evaluations of the loop) are the run's statistics
  (RunStats.watch_loops): its summary prints them, which is the note that the loop was solved.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import SimulationError
from .loops import AlgebraicLoop, order_blocks

TOL = 1e-12              # |r| <= TOL (1 + |v|), largest entries
MAX_ITERATIONS = 50
HALVINGS = 8             # a Newton step that does not lower |r| is halved up to this many times
FD_STEP = 1.5e-8         # forward differences: h = FD_STEP (1 + |v|)
SINGULAR = 1e-12         # a Jacobian whose reciprocal condition number is below this is singular (exact)
SINGULAR_FD = 1e-7       # ... by differences (their own error is about FD_STEP)


@dataclass
class LoopCounts:
    """What one loop's solver did in a run (RunStats keeps these)."""

    text: str
    solves: int = 0
    iterations: int = 0
    most: int = 0          # iterations of the hardest solve
    evaluations: int = 0   # evaluations of the loop's blocks (g), differences included

    def line(self) -> str:
        def n(k: int, what: str) -> str:
            return f"{k:,} {what}" + ("" if k == 1 else "s")
        return (f"algebraic loop {self.text} solved by Newton: {n(self.solves, 'solve')}, "
                f"{n(self.iterations, 'iteration')} (at most {self.most} in one), "
                f"{n(self.evaluations, 'evaluation')} of its blocks")


def exact_jacobian(plan, loop: AlgebraicLoop, params: dict) -> np.ndarray | None:
    """I - dg/dv from the blocks' D (linearize) chained along the loop's order: (n, n), or (B, n, n) for
    a batch's stacked parameters (a D of shape (outputs, inputs, B)); None when a block of the loop
    is not linear with an exact model."""
    atoms = plan.checked.atoms
    n = len(loop.cut)
    sens = {c: np.eye(n)[k][:, None] for k, c in enumerate(loop.cut)}  # d(signal)/dv so far: (n, 1 or B)
    inside = set(loop.blocks)
    for i in loop.blocks:
        info, p = atoms[i].info, params[i]
        b = info.block
        try:
            if not b.linear or b.linear_how(p) != "exact" or b.vector_valued(p) or b.output_limits(p) is not None:
                return None  # (a clipped output is linear only inside its limits)
            D = np.asarray(b.linearize(p)[3], dtype=float)
        except (NotImplementedError, ValueError, TypeError):
            return None
        drivers = atoms[i].drivers
        if D.shape[:2] != (len(info.outputs), len(drivers)) or D.ndim > 3:
            return None
        rows = [sum((D[j, k] * sens[d] for k, d in enumerate(drivers) if d[0] in inside), np.zeros((n, 1)))
                for j in range(len(info.outputs))]
        for j, row in enumerate(rows):
            sens[(i, j)] = row
    try:
        G = np.stack(np.broadcast_arrays(*[sens[c] for c in loop.cut]))  # (n, n, 1 or B)
    except ValueError:  # stacked along different lengths
        return None
    J = (np.eye(n)[:, :, None] - G).transpose(2, 0, 1)
    return J[0] if J.shape[0] == 1 else J


class LoopSolver:
    """Newton on one loop's cut values; called with (t, g), returns the solution (a tuple, one value a signal)."""

    def __init__(self, loop: AlgebraicLoop, jacobian: np.ndarray | None, batch: bool):
        self.loop = loop
        self.J = jacobian
        self.batch = batch
        self.counts = LoopCounts(loop.text())
        self.last = None  # the last solution (warm start)

    def reset(self) -> None:
        self.last = None
        self.counts = LoopCounts(self.loop.text())

    def __call__(self, t: float, g):
        c = self.counts
        c.solves += 1
        last = self.last
        if not self.batch and len(self.loop.cut) == 1 and (last is None or isinstance(last, float)):
            got = self._scalar(t, g, 0.0 if last is None else last)
            if got is not None:
                return got
        return self._arrays(t, g)

    # --- one variant, one cut signal, floats ---------------------------------------------------
    def _scalar(self, t: float, g, v: float):
        """(solution,) on floats; None when the values are not floats (the array path takes them)."""
        c = self.counts
        (gv,) = g((v,))
        c.evaluations += 1
        if not isinstance(gv, float):
            return None
        r = v - gv
        it = 0
        exact = self.J is not None
        while not abs(r) <= TOL * (1.0 + abs(v)):
            if r != r or abs(r) == math.inf:
                return (gv,)  # NaN/Inf from the blocks: the run's checks name the block
            it += 1
            if it > MAX_ITERATIONS:
                raise self._failed(it - 1, self._no_solution(t, np.array([[v]]), np.array([[r]])))
            if exact:
                J = float(self.J[0, 0])
            else:
                h = FD_STEP * (1.0 + abs(v))
                (gh,) = g((v + h,))
                c.evaluations += 1
                J = 1.0 - (gh - gv) / h
            if not abs(J) > (SINGULAR if exact else SINGULAR_FD):
                raise self._failed(it - 1, self._singular(t, np.array([[v]]), np.array([[r]])))
            dv, lam = r / J, 1.0
            for k in range(HALVINGS + 1):
                vn = v - lam * dv
                (gn,) = g((vn,))
                c.evaluations += 1
                rn = vn - gn
                if abs(rn) < abs(r) or k == HALVINGS:
                    break
                lam *= 0.5
            if exact and not abs(rn) <= TOL * (1.0 + abs(vn)):
                exact = False  # not linear after all (the panel changed a gain): by differences from here
            v, gv, r = vn, gn, rn
        c.iterations += it
        if it > c.most:
            c.most = it
        self.last = v
        return (v,)

    # --- vectors, a batch: values packed as (n, B) ------------------------------------------
    def _arrays(self, t: float, g):
        c = self.counts
        batch = self.batch
        packing: list = []

        def G(V):
            c.evaluations += 1
            return _pack(g(_unpack(V, packing, batch)), batch)[0]

        if not isinstance(self.last, tuple):  # from zeros (a float: the scalar path's, not these values')
            Gv, packing[:] = _pack(g((0.0,) * len(self.loop.cut)), batch)
            c.evaluations += 1
            V = np.zeros_like(Gv)
            if not batch and any(shape != () for _, shape in packing):
                Gv = G(V)  # vector signals: from zeros of their shape
        else:
            V, packing[:] = self.last
            Gv = G(V)
        if Gv.shape != V.shape:  # a batch whose values were all alike until now
            V = np.broadcast_to(V, Gv.shape).copy()
            packing[:] = [(m, shape) for m, shape in _pack(_unpack(Gv, packing, batch), batch)[1]]
        R = V - Gv
        exact = self.J is not None
        it = 0
        while True:
            bad = ~np.all(np.isfinite(R), axis=0)
            done = bad | (np.max(np.abs(R), axis=0) <= TOL * (1.0 + np.max(np.abs(V), axis=0)))
            if done.all():
                break
            it += 1
            if it > MAX_ITERATIONS:
                raise self._failed(it - 1, self._no_solution(t, V, R, np.flatnonzero(~done)))
            act = ~done
            J = self._jacobian(V, Gv, G, exact)
            rc = _rcond(J[act])
            singular = ~(rc > (SINGULAR if exact else SINGULAR_FD))
            if singular.any():
                raise self._failed(it - 1, self._singular(t, V, R, np.flatnonzero(act)[singular]))
            dV = np.zeros_like(V)
            dV[:, act] = np.linalg.solve(J[act], R[:, act].T[..., None])[..., 0].T
            V, Gv, R = self._line_search(V, R, dV, act, G)
            if exact and np.any(np.max(np.abs(R), axis=0) > TOL * (1.0 + np.max(np.abs(V), axis=0))):
                exact = False
        c.iterations += it
        if it > c.most:
            c.most = it
        if bad.any():  # NaN/Inf variants keep what their blocks gave
            V = np.where(bad, Gv, V)
        self.last = (V, list(packing))
        return _unpack(V, packing, batch)

    def _jacobian(self, V, Gv, G, exact: bool) -> np.ndarray:
        """(B, m, m): I - dg/dv of each variant, exact or by forward differences."""
        m, B = V.shape
        if exact and self.J.shape[-2:] == (m, m) and (self.J.ndim == 2 or self.J.shape[0] == B):
            return np.broadcast_to(self.J, (B, m, m))
        J = np.empty((B, m, m))
        for k in range(m):
            h = FD_STEP * (1.0 + np.abs(V[k]))
            Vk = V.copy()
            Vk[k] += h
            J[:, :, k] = (-(G(Vk) - Gv) / h).T
            J[:, k, k] += 1.0
        return J

    @staticmethod
    def _line_search(V, R, dV, act, G):
        norm = np.max(np.abs(R), axis=0)
        lam = np.ones(V.shape[1])
        for k in range(HALVINGS + 1):
            Vn = V - lam * dV
            Gn = G(Vn)
            Rn = Vn - Gn
            worse = act & ~(np.max(np.abs(Rn), axis=0) < norm)
            if not worse.any() or k == HALVINGS:
                return Vn, Gn, Rn
            lam = np.where(worse, lam * 0.5, lam)
        return Vn, Gn, Rn

    # --- failures -----------------------------------------------------------------------------
    def _failed(self, iterations: int, error: SimulationError) -> SimulationError:
        """error, with the iterations of the failed solve counted."""
        self.counts.iterations += iterations
        self.counts.most = max(self.counts.most, iterations)
        return error

    def _where(self, V, R, cols=None) -> str:
        """Where the solve failed: the cut values and the residual (of the worst of the columns cols)."""
        cols = np.arange(R.shape[1]) if cols is None else np.asarray(cols)
        col = int(cols[np.argmax(np.max(np.abs(R[:, cols]), axis=0))])
        vals = ", ".join(f"{n} = {V[k, col]:.6g}" for k, n in enumerate(self.loop.cut_names) if k < V.shape[0])
        variant = f" (variant {col} of the batch)" if self.batch and R.shape[1] > 1 else ""
        return f"at {vals}{variant}, residual |r| = {np.max(np.abs(R[:, col])):.3g}"

    def _singular(self, t, V, R, cols=None) -> SimulationError:
        return SimulationError(
            f"{self.loop.describe()}: no unique solution: the Jacobian of r(v) = v - g(v) is singular "
            f"{self._where(V, R, cols)} (the loop's gain is 1 there). Fix: change a gain on the loop, or open it with "
            "a unit_delay, an integrator or a strictly proper block", t=t, code="E320")

    def _no_solution(self, t, V, R, cols=None) -> SimulationError:
        return SimulationError(
            f"{self.loop.describe()}: no solution found in {MAX_ITERATIONS} Newton iterations "
            f"{self._where(V, R, cols)}. "
            "Fix: check that the loop has a solution for these inputs (a saturation or a switch on the loop may "
            "leave it none), or open it with a unit_delay, an integrator or a strictly proper block",
            t=t, code="E321")


def _rcond(J: np.ndarray) -> np.ndarray:
    if J.shape[-1] == 1:
        return np.abs(J[:, 0, 0])
    with np.errstate(all="ignore"):
        return 1.0 / np.linalg.cond(J)


def _pack(vals, batch: bool) -> tuple[np.ndarray, list]:
    """Values (floats, arrays; a batch's of shape (B,)) as one (n, B) array, and how to unpack it."""
    arrs = [np.asarray(v, dtype=float) for v in vals]
    if batch:
        B = max((a.shape[-1] for a in arrs if a.ndim), default=1)
        cols = [np.broadcast_to(a, (B,)).reshape(1, B) if a.ndim == 0 else a.reshape(-1, B) for a in arrs]
    else:
        cols = [a.reshape(-1, 1) for a in arrs]
    return np.vstack(cols), [(col.shape[0], a.shape) for col, a in zip(cols, arrs)]


def _unpack(V: np.ndarray, packing: list, batch: bool) -> tuple:
    """The values _pack packed (a scalar as a float, a batch's as rows of shape (B,))."""
    out, k = [], 0
    for m, shape in packing:
        part = V[k:k + m]
        k += m
        if shape == () and part.shape[1] == 1:
            out.append(float(part[0, 0]))
        elif batch:
            out.append(part[0] if m == 1 else part)
        else:
            out.append(part.reshape(shape))
    return tuple(out)


class LoopSolvers:
    """The solvers of a compiled system's loops, made on first use from their keys (the generated
    code's literals); in its namespace as LOOPS, `SOLVE(t, g, key)` its solve."""

    def __init__(self, plan, params: dict, batch: bool):
        self.plan, self.params, self.batch = plan, params, batch
        self.solvers: dict[tuple, LoopSolver] = {}
        self.register = None  # hears each solver's counts (RunStats.watch_loops)

    def solve(self, t: float, g, key: tuple):
        s = self.solvers.get(key)
        if s is None:
            s = self.solvers[key] = self._make(key)
        return s(t, g)

    def _make(self, key: tuple) -> LoopSolver:
        blocks, cut = key
        loop = _sub_loop(self.plan, blocks, cut)
        s = LoopSolver(loop, exact_jacobian(self.plan, loop, self.params), self.batch)
        if self.register is not None:
            self.register(s.counts)
        return s

    def reset(self, register) -> None:
        """A new run: no warm start, fresh counts, each given to register (the run's statistics)."""
        self.register = register
        for s in self.solvers.values():
            s.reset()
            register(s.counts)


def _sub_loop(plan, blocks: tuple, cut: tuple) -> AlgebraicLoop:
    atoms = plan.checked.atoms
    inside = set(blocks)
    edges = tuple(sorted((d[0], d[1], i) for i in blocks if atoms[i].info.feedthrough
                         for d in atoms[i].drivers if d is not None and d[0] in inside))
    return AlgebraicLoop(tuple(blocks), tuple(cut), edges, tuple(atoms[i].info.name for i in blocks),
                         tuple(f"{atoms[i].info.name}.{atoms[i].info.outputs[j].name}" for i, j in cut))


def last_solutions(system) -> dict:
    """(block, port) -> value of every cut signal at its loop's last solution (what the run's diagnosis
    evaluates the loop's blocks from, gflow.diagnose): NaN for a loop not solved yet."""
    solvers = system.namespace.get("LOOPS")
    out: dict = {}
    for s in (solvers.solvers.values() if solvers is not None else ()):
        last = s.last
        if isinstance(last, tuple):
            values = _unpack(*last, s.batch)
        else:
            values = (math.nan if last is None else last,) * len(s.loop.cut)
        out.update(zip(s.loop.cut, values))
    return out


def loop_namespace(plan, params: dict, batch: bool) -> dict:
    """What the generated code of a plan with loops needs: LOOPS and SOLVE ({} without loops)."""
    if not plan.algebraic_loops:
        return {}
    solvers = LoopSolvers(plan, params, batch)
    return {"LOOPS": solvers, "SOLVE": solvers.solve}


def solve_on_values(plan, loop: AlgebraicLoop, t: float, vals: dict, compute) -> None:
    """Solve `loop` on a dict of signal values (block, port) -> value, compute(i) evaluating block i's
    outputs into it (the operating point of gflow.linearize_point): the cut signals solved for, then
    every signal of the loop computed from the solution."""
    def g(v):
        for c, value in zip(loop.cut, v):
            vals[c] = value
        for i in loop.blocks:
            compute(i)
        return tuple(vals[c] for c in loop.cut)

    params = {i: plan.checked.atoms[i].info.params for i in loop.blocks}
    g(LoopSolver(loop, exact_jacobian(plan, loop, params), batch=False)(t, g))


# --- the generated code ----------------------------------------------------------------------

def loop_steps(walk, loop: AlgebraicLoop, need: set, fresh: set) -> list:
    """The walk's steps (gflow.codegen.walk) for the blocks of `loop` in need, where the loop stands in
    the plan's order: the held ones read (those not fresh), the rest in order, and for each loop
    still closed among them a Step('solve', its first block, the AlgebraicLoop) before its blocks'
    steps, which then compute them from the solution."""
    from .codegen.walk import Step
    atoms = walk.atoms
    members = [i for i in loop.blocks if i in need and atoms[i].info.outputs]
    held = [i for i in members if walk.held(i) and i not in fresh]
    computed = [i for i in members if i not in held]
    steps = [st for i in held for st in walk.block_steps(i, fresh)]
    edges = [(d[0], d[1], i) for i in computed if atoms[i].info.feedthrough for d in atoms[i].drivers if d is not None]
    for it in order_blocks(computed, edges, lambda i: atoms[i].info.name,
                           lambda i, j: f"{atoms[i].info.name}.{atoms[i].info.outputs[j].name}"):
        if isinstance(it, AlgebraicLoop):
            steps.append(Step("solve", it.blocks[0], it))
            steps += [st for i in it.blocks for st in walk.block_steps(i, fresh)]
        else:
            steps += walk.block_steps(it, fresh)
    return steps


def solve_lines(gen, loop: AlgebraicLoop, following: list) -> list:
    """The Python of a Step('solve'): def L<b>(v), the loop's blocks from the cut values v (their steps,
    the ones that follow), returning what they compute for the cut signals; then the cut signals =
    SOLVE(t, L<b>, key). The steps that follow then compute the loop's blocks from the solution."""
    inside = set(loop.blocks)
    own = []
    for st in following:
        if st.block not in inside or st.how == "solve":
            break
        own.append(st)
    cut = "".join(f"{gen.sig(i, j)}, " for i, j in loop.cut)
    fn = f"L{loop.blocks[0]}"
    lines = [(f"def {fn}(v):  # algebraic loop {loop.text()}: its blocks from the cut values", None),
             (f"    {cut}= v", None)]
    lines += [(f"    {text}", origin) for text, origin in gen.output_lines(own)]
    lines.append((f"    return ({cut})", None))
    lines.append((f"{cut}= SOLVE(t, {fn}, {loop.key!r})", None))
    return lines
