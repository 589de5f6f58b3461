"""One block's linear model about the operating point: exact from its `linearize`, else central differences."""

from __future__ import annotations

import numpy as np

from .linearize_models import BlockModel, LinearizationError, OperatingPoint
from .linearize_point import state_of

REL_STEP = 6e-6        # central differences: ~ cube root of machine epsilon, relative
CORNER_RTOL = 1e-4     # one-sided slopes differing by more than this: a corner


def _as_abcd(res):
    """(A, B, C, D[, dt]) or a state-space object -> four 2-D float arrays and dt (or None)."""
    dt = None
    if hasattr(res, "A") and hasattr(res, "D"):
        mats, dt = (res.A, res.B, res.C, res.D), getattr(res, "dt", None)
    else:
        res = tuple(res)
        mats = res[:4]
        if len(res) > 4:
            dt = res[4]
    A, B, C, D = (np.atleast_2d(np.asarray(m, dtype=float)) for m in mats)
    if dt in (0, True):
        dt = None
    if A.size == 0:
        return np.zeros((0, 0)), np.zeros((0, D.shape[1])), np.zeros((D.shape[0], 0)), D, dt
    n = A.shape[0]
    return A.reshape(n, n), B.reshape(n, -1), C.reshape(-1, n), D, dt


def _jacobian(f, v: np.ndarray, out_size: int) -> np.ndarray:
    J = np.zeros((out_size, v.size))
    for k in range(v.size):
        h = REL_STEP * max(1.0, abs(v[k]))
        vp, vm = v.copy(), v.copy()
        vp[k] += h
        vm[k] -= h
        J[:, k] = (f(vp) - f(vm)) / (2 * h)
    return J


def _vec(y, size: int) -> np.ndarray:
    parts = y if isinstance(y, tuple) else (y,)
    return np.array([float(np.asarray(p, dtype=float).reshape(())) for p in parts], dtype=float).reshape(size)


def block_model(plan, i: int, op: OperatingPoint) -> BlockModel:
    """The linear model of atom i about the operating point (raises LinearizationError)."""
    atom = plan.checked.atoms[i]
    info = atom.info
    blk, p = info.block, info.params
    name, tname = info.name, blk.type_name
    n_in, n_out = len(info.inputs), len(info.outputs)
    u0 = np.array([op.values[d] for d in atom.drivers], dtype=float)
    kind = plan.kind(i)
    if blk.hardware:
        raise LinearizationError(f"'{name}' ({tname}) talks to hardware and has no model to linearize")
    if n_in == 0:
        vals = ", ".join(f"{op.values[(i, j)]:g}" for j in range(n_out))
        return BlockModel(i, name, tname, "source", np.zeros((0, 0)), np.zeros((0, 0)),
                          np.zeros((n_out, 0)), np.zeros((n_out, 0)), how=f"source, held at {vals}")
    dt = info.timing[0] if kind == "discrete" else None  # an offset shifts the instants, not the model
    try:
        exact = _as_abcd(blk.linearize(p))
    except NotImplementedError:
        exact = None
    if exact is not None:
        A, B, C, D, edt = exact
        if B.shape[1] != n_in or C.shape[0] != n_out:
            raise LinearizationError(f"'{name}' ({tname}): its linearize() gives {B.shape[1]} inputs and "
                                     f"{C.shape[0]} outputs, the block has {n_in} and {n_out}")
        if kind == "discrete" and A.shape[0] and edt is not None and abs(edt - dt) > 1e-12 * dt:
            raise LinearizationError(f"'{name}' ({tname}): its linearize() model has sample time {edt:g} s, "
                                     f"the block runs every {dt:g} s")
        if kind == "major" and A.shape[0] and edt is not None:
            raise LinearizationError(f"'{name}' ({tname}) is updated once per solver step; "
                                     "its dynamics have no fixed sample time to analyse")
        # a sampled block is 'discrete' even without states: its output is held between its hits; a
        # MAJOR block's model (a transport delay's Pade approximant) is continuous, in states of its own
        k = "discrete" if kind == "discrete" else "static" if A.shape[0] == 0 else "continuous"
        m = BlockModel(i, name, tname, k, A, B, C, D, dt if k == "discrete" else None, how=blk.linear_how(p))
        m.warning = _limited(plan, i, op, m, u0)
        return m
    if kind == "major":
        raise LinearizationError(f"'{name}' ({tname}) is updated once per solver step (its output depends on "
                                 "the step taken) and has no linear model; remove it for the analysis or "
                                 "replace it by a linear block")
    x0 = np.array(state_of(plan, i, op.x, op.z) if info.n_states else np.zeros(0), dtype=float)
    t = op.t
    n = x0.size
    ft = info.feedthrough

    def out(xv, uv):
        return _vec(blk.output(t, xv if n else None, tuple(uv) if ft else None, p), n_out)

    def state_fn(xv, uv):
        f = blk.derivative if kind == "continuous" else blk.update
        return np.asarray(f(t, xv, tuple(uv), p), dtype=float).reshape(n)

    try:
        C = _jacobian(lambda xv: out(xv, u0), x0, n_out) if n else np.zeros((n_out, 0))
        D = _jacobian(lambda uv: out(x0, uv), u0, n_out) if ft else np.zeros((n_out, n_in))
        A = _jacobian(lambda xv: state_fn(xv, u0), x0, n) if n else np.zeros((0, 0))
        B = _jacobian(lambda uv: state_fn(x0, uv), u0, n) if n else np.zeros((0, n_in))
    except (ValueError, ArithmeticError, TypeError, IndexError) as e:
        raise LinearizationError(f"'{name}' ({tname}) could not be evaluated near the operating point: {e}") \
            from None
    if not all(np.all(np.isfinite(m)) for m in (A, B, C, D)):
        raise LinearizationError(f"'{name}' ({tname}) has no finite slope at the operating point "
                                 f"(inputs {', '.join(f'{v:g}' for v in u0)})")
    k = "discrete" if kind == "discrete" else "static" if n == 0 else "continuous"
    m = BlockModel(i, name, tname, k, A, B, C, D, dt if k == "discrete" else None)
    if blk.linear:
        m.how = "numerical Jacobian of a linear block"
    elif k == "static" and n_in == 1 and n_out == 1:
        m.how, m.warning = _slope_note(out, x0, u0, D[0, 0])
    else:
        m.how = "numerical Jacobian at the operating point (inputs " + ", ".join(f"{v:g}" for v in u0) + ")"
    return m


def _limited(plan, i: int, op: OperatingPoint, m: BlockModel, u0: np.ndarray) -> str:
    """A warning when the block's actual output differs from its exact model's (a limit is active)."""
    info = plan.checked.atoms[i].info
    xi = state_of(plan, i, op.x, op.z)
    x0 = np.zeros(m.n) if xi is None or len(xi) != m.n else np.asarray(xi, dtype=float)
    predicted = m.C @ x0 + m.D @ u0
    actual = np.array([op.values[(i, j)] for j in range(len(info.outputs))])
    if np.allclose(predicted, actual, rtol=1e-6, atol=1e-9):
        return ""
    return (f"its output at the operating point is {', '.join(f'{v:g}' for v in actual)}, its linear model "
            f"gives {', '.join(f'{v:g}' for v in predicted)}: a limit is active there, which the model ignores")


def _slope_note(out, x0, u0, slope: float) -> tuple[str, str]:
    """How a static nonlinear SISO block was linearized, and a warning if the slope misleads."""
    u = u0[0]
    h = REL_STEP * max(1.0, abs(u))
    y0 = out(x0, u0)[0]
    right = (out(x0, u0 + h)[0] - y0) / h
    left = (y0 - out(x0, u0 - h)[0]) / h
    text = f"slope {slope:.6g} at u = {u:g}"
    if abs(right - left) > CORNER_RTOL * max(1.0, abs(right), abs(left)):
        return (text + f" (at a corner: slope {left:.6g} to the left, {right:.6g} to the right; "
                "their mean is used)",
                "the operating point is on a corner of the block's curve; the model holds only on average")
    if slope == 0:
        return (text + " (flat: saturated or in a dead band here)",
                "the block passes no small signal at this operating point, so the loop through it is open")
    return text + " (linear region)", ""

