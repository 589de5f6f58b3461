"""Run failures diagnosed: the block and the time where a simulation went NaN/Inf or a block's function raised."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .errors import BlockRuntimeError, GflowError, SolverError

if TYPE_CHECKING:
    from .compile import CompiledSystem
    from .runstats import RunStats


def evaluate_step_by_step(system: CompiledSystem, t: float, x):
    """Evaluate every block's outputs and derivatives one by one (slow, for diagnosis).

    Yields (block name, what, value, u, state) for each call, in evaluation order, with the
    held outputs of sampled blocks as the compiled code uses them; raises nothing itself:
    an exception is yielded as the value, and ends the walk.
    """
    plan = system.plan
    atoms = plan.checked.atoms
    held = getattr(getattr(system, "_gen", None), "held_index", {})
    vals: dict[tuple[int, int], object] = {}
    if plan.algebraic_loops:  # the loops' cut signals at their last solution, read before their blocks compute them
        from .algebraic import last_solutions
        vals.update(last_solutions(system))
    Z = system.Z
    for i in plan.order:
        info = atoms[i].info
        if plan.kind(i) == "discrete" and (i, 0) in held:
            for j in range(len(info.outputs)):
                vals[(i, j)] = system.H[held[(i, j)]]
            continue
        if i in plan.x_slices:
            a, b = plan.x_slices[i]
            st = x[a:b]
        elif i in plan.z_slices:
            a, b = plan.z_slices[i]
            st = Z[a:b]
        else:
            st = None
        u = tuple(vals.get(d, np.nan) for d in atoms[i].drivers) if info.feedthrough else None
        if not info.outputs:
            continue
        try:
            y = info.block.output(t, st, u, info.params)
        except Exception as e:  # noqa: BLE001 - reported to the user with the block
            yield info.name, "output", e, u, st
            return
        ys = y if len(info.outputs) > 1 else (y,)
        for j, v in enumerate(ys):
            vals[(i, j)] = v
        yield info.name, "output", y, u, st
    for i in sorted(plan.x_slices):
        info = atoms[i].info
        a, b = plan.x_slices[i]
        u = tuple(vals.get(d, np.nan) for d in atoms[i].drivers)
        try:
            modes = (system.M[slice(*plan.m_slices[i])],) if i in plan.m_slices else ()
            dx = info.block.derivative(t, x[a:b], u, info.params, *modes)
        except Exception as e:  # noqa: BLE001
            yield info.name, "derivative", e, u, x[a:b]
            return
        yield info.name, "derivative", dx, u, x[a:b]


def finite(v) -> bool:
    try:
        return bool(np.all(np.isfinite(v)))
    except TypeError:  # not numeric (a tuple of a multi-output block): check each
        return all(finite(w) for w in v)


def still_running(values, alive, t: float, stats: RunStats) -> bool:
    """A batch: mark the variants (last axis) with NaN/Inf among values failed at t; False when none is left.

    A failed variant's column runs on unchecked (the columns never mix) and is left out of
    the step-size control; the caller learns which failed from stats.failed_variants.
    Not a batch (alive is None): False, so the run stops with its error.
    """
    if alive is None:
        return False
    n = len(alive)
    bad = np.zeros(n, dtype=bool)
    for v in values:
        a = np.asarray(v, dtype=float)
        if a.ndim and a.shape[-1] == n:
            bad |= ~np.all(np.isfinite(a.reshape(-1, n)), axis=0)
        elif not np.all(np.isfinite(a)):
            bad[:] = True
    for k in np.flatnonzero(bad & alive):
        stats.record_failed_variant(int(k), t)
    alive &= ~bad
    return bool(alive.any())


def finite_row(row) -> bool:
    try:
        total = sum(row)  # one pass and one test for the common case
    except (TypeError, ValueError):  # signals of different shapes
        return all(finite(v) for v in row)
    # a total can overflow although every value is finite: then look at each
    ok = math.isfinite(total) if isinstance(total, float) else bool(np.all(np.isfinite(total)))
    return ok or all(finite(v) for v in row)


def _origin(system: CompiledSystem, t: float, x):
    """(block, what, t, values) of the first block whose value went bad from finite inputs and state."""
    for name, what, val, u, st in evaluate_step_by_step(system, t, x):
        if isinstance(val, BaseException):
            return name, f"{what} raised {type(val).__name__}: {val}", t, _shown(u, st)
        if not finite(val) and (u is None or finite(u)) and (st is None or finite(st)):
            kind = "NaN" if np.any(np.isnan(np.asarray(val, dtype=float))) else "Inf"
            return name, f"{what} became {kind}", t, _shown(u, st)
    return None


def _shown(u, st) -> str:
    parts = []
    if u:
        parts.append(f"input u = {tuple(_plain(v) for v in u)}")
    if st is not None and np.size(st):
        parts.append(f"state x = {_plain(st)}")
    return ", ".join(parts)


def nonfinite_error(system: CompiledSystem, tab, t: float, x, h: float, K, t_cap: float, at=None) -> SolverError:
    """The error for a NaN/Inf: the first block that produced it, looking at every stage of the step."""
    points = []
    if at is not None:
        points.append(at)
    if K is not None:  # the points the failing step evaluated f at, in order
        points.extend(tab.stage_points(t, x, h, K, t_cap))
    else:
        points.append((t, x))
    for tp, xp in points:
        if not finite(xp):
            continue
        found = _origin(system, tp, xp)
        if found:
            name, what, when, values = found
            return SolverError(f"its {what}" + (f" ({values})" if values else "") + ": an input outside the "
                               "block's domain (a division by zero, the root of a negative number) or a diverging "
                               "solution; check the signals feeding it, or the step size",
                               t=when, block=name, code="E310")
    if K is None:
        x_new, t_bad = x, t
    else:
        x_new = points[-1][1] if tab.fsal else x + sum(h * w * K[j] for j, w in tab.weights)
        t_bad = t + h
    atoms = system.plan.checked.atoms
    bad = [atoms[i].info.name for i, (a, b) in sorted(system.plan.x_slices.items())
           if not finite(np.asarray(x_new)[a:b])]
    return SolverError(f"the state of {', '.join(bad) or 'a block'} became NaN or Inf: the solution is diverging "
                       f"(an unstable loop, or a step too large for {tab.name}): try a smaller step or another "
                       "solver, or check the loop's stability", t=t_bad, block=bad[0] if bad else None, code="E310")


_PLAN_FILE = "<gflow plan: "


def diagnose_exception(system: CompiledSystem, t: float, x, exc: Exception) -> GflowError | None:
    """A BlockRuntimeError naming the block whose function raised, with its t, u and x.

    The generated code's frame says which line raised (its function's line table: the block and
    its role there) and holds the values it passed; when the exception did not come from a
    block's function (a gflow bug), None.
    """
    tb = exc.__traceback__
    frame_tb = None
    while tb is not None:
        if tb.tb_frame.f_code.co_filename.startswith(_PLAN_FILE):
            frame_tb = tb
        tb = tb.tb_next
    if frame_tb is not None:
        key = frame_tb.tb_frame.f_code.co_filename[len(_PLAN_FILE):-1]
        found = system.origin(key, frame_tb.tb_lineno) if hasattr(system, "origin") else None
        if found:
            return _block_error(system, found[0], found[1], frame_tb.tb_frame.f_locals, exc)

    for name, what, val, u, st in evaluate_step_by_step(system, t, x):
        if isinstance(val, BaseException):
            return BlockRuntimeError(f"{what} raised {type(val).__name__}: {val}", t=t, block=name,
                                     u=u, x=None if st is None else np.asarray(st).tolist(), cause=val)
    return None


def _block_error(system: CompiledSystem, i: int, what: str, local: dict, exc: Exception) -> BlockRuntimeError:
    plan = system.plan
    atom = plan.checked.atoms[i]
    t = float(local.get("t", math.nan))
    u = None
    if what != "output" or atom.info.feedthrough:
        names = [f"s{plan.signal_index[d]}" for d in atom.drivers]
        if all(n in local for n in names):
            u = tuple(_plain(local[n]) for n in names)
    st = None
    if i in plan.x_slices and "x" in local:
        a, b = plan.x_slices[i]
        st = np.asarray(local["x"])[a:b].tolist()
    elif i in plan.x_slices and f"q{plan.x_slices[i][0]}" in local:  # the state as the float code's locals
        a, b = plan.x_slices[i]
        st = [float(local[f"q{k}"]) for k in range(a, b)]
    elif i in plan.z_slices:
        a, b = plan.z_slices[i]
        st = np.asarray(system.Z)[a:b].tolist()
    return BlockRuntimeError(f"its {what} raised {type(exc).__name__}: {exc}", t=t, block=atom.info.name,
                             u=u, x=st, cause=exc)


def _plain(v):
    return float(v) if np.ndim(v) == 0 else np.asarray(v).tolist()
