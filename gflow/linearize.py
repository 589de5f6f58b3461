"""Linearization: a checked diagram's small-signal state-space model about an operating point.

Each block gets its own linear model (A, B, C, D) about the operating point: exact from
`Block.linearize(p)` when the block implements it, otherwise central-difference Jacobians
of its output, derivative (continuous) or update (sampled) functions. The block models are
then interconnected from the plan's wiring (each input's driver), the algebraic part solved
once, which gives the diagram's model from an injected input to the measured signals.

Definitions (see docs/linear.md):
- injecting at a signal: a source's output is replaced by the external input w; any
  other block's output gets w added (a disturbance entering there);
- breaking the loop at a signal b: the blocks that read b read an external input v
  instead, and b (as its own block computes it) is measured; the loop transfer is
  L = -(b / v), so that with negative feedback the closed loop at b is 1 / (1 + L);
- time: all continuous: in s. Any sampled block: in z at its sample time, the
  continuous part discretised with a zero-order hold on its inputs (exact at the
  sample instants for a step input); more than one sample rate is refused.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import GflowError

REL_STEP = 6e-6        # central differences: ~ cube root of machine epsilon, relative
CORNER_RTOL = 1e-4     # one-sided slopes differing by more than this: a corner
REST_BEFORE_S = 1e-9   # at rest, sources are evaluated this long (relative) before the start


class LinearizationError(GflowError, ValueError):
    """The diagram (or the command) cannot give a linear model; says which blocks and why."""

    exit_status = 2
    code = "E330"

    def __str__(self) -> str:
        return f"error[{self.code}]: {super().__str__()}"


@dataclass
class OperatingPoint:
    """Where the diagram is linearized: time, states and every signal's value there."""

    t: float
    x: np.ndarray                         # continuous states (plan layout)
    z: np.ndarray                         # discrete states (plan layout)
    values: dict[tuple[int, int], float]  # (atom, output) -> value
    how: str                              # 'at rest ...' or 'simulated to t = ...'


@dataclass
class BlockModel:
    """One block's linear model: y = C x + D u, and x' (continuous) or x+ (sampled) = A x + B u."""

    index: int
    name: str
    type: str
    kind: str                 # 'source', 'static', 'continuous' or 'discrete'
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float | None = None
    how: str = ""             # 'exact', 'numerical Jacobian', 'slope ...', 'held ...'
    warning: str = ""         # something the user should know (flat, at a corner)

    @property
    def n(self) -> int:
        return self.A.shape[0]


@dataclass
class LinearModel:
    """The interconnected model: x' (or x+) = A x + B w, y = C x + D w."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float | None                     # None: continuous (s); else the sample time (z)
    inputs: list[str]
    outputs: list[str]
    notes: list[str] = field(default_factory=list)

    def ss(self):
        import control
        # control's signal names may not contain '.', so ours stay on this object
        return control.ss(self.A, self.B, self.C, self.D, 0 if self.dt is None else self.dt)


@dataclass
class Linearization:
    """What `linearize` returns: the closed loop, the loop transfer (if broken), and how."""

    closed: LinearModel                  # input -> output, loop intact
    loop: LinearModel | None             # v -> -b with the loop broken at b: L (SISO)
    blocks: list[BlockModel]
    op: OperatingPoint
    input: str
    output: str
    loop_at: str | None
    dt: float | None

    @property
    def domain(self) -> str:
        return "s" if self.dt is None else "z"


# --- the operating point -------------------------------------------------------------------

def evaluate_signals(plan, t: float, x: np.ndarray, z: np.ndarray,
                     replace: dict | None = None, add: dict | None = None, t_sources: float | None = None) -> dict:
    """Every block output at (t, x, z), discrete outputs computed fresh; replace/add edit signals.

    t_sources: the time at which blocks without inputs are evaluated (default t).
    """
    replace, add = replace or {}, add or {}
    atoms = plan.checked.atoms
    vals: dict[tuple[int, int], float] = {}
    for i in plan.order:
        info = atoms[i].info
        if not info.outputs:
            continue
        st = _state_of(plan, i, x, z)
        u = tuple(vals[d] for d in atoms[i].drivers) if info.feedthrough else None
        ti = t if (t_sources is None or info.inputs) else t_sources
        y = info.block.output(ti, st, u, info.params)
        ys = y if len(info.outputs) > 1 else (y,)
        for j, v in enumerate(ys):
            key = (i, j)
            if key in replace:
                v = replace[key]
            elif key in add:
                v = v + add[key]
            vals[key] = v
    return vals


def _state_of(plan, i, x, z):
    if i in plan.x_slices:
        a, b = plan.x_slices[i]
        return x[a:b]
    if i in plan.z_slices:
        a, b = plan.z_slices[i]
        return z[a:b]
    return None


def _final_state(model, stop: float):
    """Simulate the model to `stop`; the continuous and discrete states reached there."""
    system = model.system
    last = {}
    signals = system.signals

    def spy(t, x):  # the logging call at the final time sees the accepted final state
        last["t"], last["x"] = t, np.array(x, dtype=float, copy=True)
        return signals(t, x)

    system.signals = spy
    try:
        result = model.run(stop=stop, output_step=min(stop - model.settings.start,
                                                      model.settings.output_step or stop))
    finally:
        system.signals = signals
    if result.error is not None:  # a failed run: exit 1, with the block and time it names
        raise result.error
    if "x" not in last or abs(last["t"] - stop) > 1e-9 * max(1.0, abs(stop)):
        raise LinearizationError(f"the simulation did not reach t = {stop:g} s")
    return last["x"], np.array(system.Z, dtype=float, copy=True)


def operating_point(model, input_signal: tuple[int, int] | None = None, *, at: float | None = None,
                    input_value: float | None = None, input_replaces: bool = True) -> OperatingPoint:
    """At rest (initial states, the injected input at input_value or 0) or simulated to `at`."""
    plan = model.plan
    if at is None:
        t = model.settings.start
        x = model.system.x0.copy()
        z = _initial_z(plan)
        value = 0.0 if input_value is None else float(input_value)
        # sources just before the start: a step at the start has not happened yet
        t_src = t - REST_BEFORE_S * max(1.0, abs(t))
        how = f"at rest: t = {t:g} s, initial states, sources as just before t"
    else:
        if not at > model.settings.start:
            raise LinearizationError(f"--at {at:g} must be after the start time {model.settings.start:g} s")
        x, z = _final_state(model, at)
        t = at
        value = input_value  # None: the input keeps the value the diagram gives it at `at`
        t_src = t
        how = f"simulated to t = {at:g} s"
    replace, add = {}, {}
    if input_signal is not None and value is not None:
        (replace if input_replaces else add)[input_signal] = value
    vals = evaluate_signals(plan, t, x, z, replace, add, t_sources=t_src)
    for key, v in vals.items():
        if np.ndim(v) != 0 and np.size(v) != 1:
            i, j = key
            info = plan.checked.atoms[i].info
            raise LinearizationError(f"signal '{info.name}.{info.outputs[j].name}' carries {np.size(v)} values; "
                                     "analyze handles scalar signals only")
    vals = {k: float(np.asarray(v, dtype=float).reshape(())) for k, v in vals.items()}
    if input_signal is not None and value is not None:
        i, j = input_signal
        info = plan.checked.atoms[i].info
        how += f", {info.name}.{info.outputs[j].name} = {vals[input_signal]:g}"
    return OperatingPoint(t, np.asarray(x, dtype=float), np.asarray(z, dtype=float), vals, how)


def _initial_z(plan) -> np.ndarray:
    z0 = np.zeros(plan.n_z)
    for i, (a, b) in plan.z_slices.items():
        z0[a:b] = plan.checked.atoms[i].info.x0
    return z0


# --- one block's model -----------------------------------------------------------------------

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
    x0 = np.array(_state_of(plan, i, op.x, op.z) if info.n_states else np.zeros(0), dtype=float)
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
    xi = _state_of(plan, i, op.x, op.z)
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


# --- interconnection ---------------------------------------------------------------------

def _signal(plan, name: str, what: str) -> tuple[int, int]:
    sigs = plan.checked.signals
    if name in sigs:
        return sigs[name]
    if "." not in name:
        outs = [s for s in sigs if s.split(".")[0] == name]
        if len(outs) == 1:
            return sigs[outs[0]]
    from .errors import did_you_mean
    hint = did_you_mean(name, sigs)
    raise LinearizationError(f"{what} '{name}' is not a signal of the diagram"
                             + (f"; {hint}" if hint else f"; signals: {', '.join(list(sigs)[:10])}"))


def signal_name(plan, key: tuple[int, int]) -> str:
    info = plan.checked.atoms[key[0]].info
    return f"{info.name}.{info.outputs[key[1]].name}"


def _zoh(A: np.ndarray, B: np.ndarray, T: float):
    from scipy.linalg import expm
    n, m = A.shape[0], B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * T)
    return E[:n, :n], E[:n, n:]


def interconnect(plan, models: list[BlockModel], inputs: list[tuple[tuple[int, int], bool]],
                 outputs: list[tuple[int, int]], break_at: tuple[int, int] | None = None,
                 names: tuple[list[str], list[str]] | None = None) -> LinearModel:
    """The diagram's model from the injected inputs (signal, replaces?) (and v at the break) to outputs."""
    sig = plan.signal_index
    N = len(sig)
    by_atom = {m.index: m for m in models}
    atoms = plan.checked.atoms
    rates = sorted({(plan.checked.atoms[m.index].info.timing) for m in models if m.kind == "discrete"})
    if len(rates) > 1:
        raise LinearizationError("the diagram has blocks sampled at " + ", ".join(
            f"{T:g} s" + (f" (offset {o:g} s)" if o else "") for T, o in rates)
            + "; analyze handles one sample rate (and offset): resample the slower blocks at the fast rate "
              "or analyse the loops separately")
    dt = rates[0][0] if rates else None
    # state layout: continuous blocks first, then discrete
    cont = [m for m in models if m.kind == "continuous"]
    disc = [m for m in models if m.kind == "discrete"]
    order = cont + disc
    xoff, n_tot = {}, 0
    for m in order:
        xoff[m.index] = n_tot
        n_tot += m.n
    n_c = sum(m.n for m in cont)
    uoff, M_tot = {}, 0
    for m in models:
        uoff[m.index] = M_tot
        M_tot += m.B.shape[1] if m.n else m.D.shape[1]
    n_e = len(inputs) + (1 if break_at is not None else 0)
    Cx = np.zeros((N, n_tot))
    Db = np.zeros((N, M_tot))
    A = np.zeros((n_tot, n_tot))
    Bb = np.zeros((n_tot, M_tot))
    S = np.zeros((M_tot, N))
    F = np.zeros((M_tot, n_e))
    E = np.zeros((N, n_e))
    discrete_rows = []
    for m in models:
        i = m.index
        a, ua = xoff.get(i, 0), uoff[i]
        m_in = len(atoms[i].drivers)
        for j in range(m.C.shape[0]):
            r = sig[(i, j)]
            Cx[r, a:a + m.n] = m.C[j]
            Db[r, ua:ua + m_in] = m.D[j]
            if m.kind == "discrete":
                discrete_rows.append(r)
        A[a:a + m.n, a:a + m.n] = m.A
        Bb[a:a + m.n, ua:ua + m_in] = m.B
        for k, d in enumerate(atoms[i].drivers):
            S[ua + k, sig[d]] = 1.0
    for k, (key, replaces) in enumerate(inputs):
        r = sig[key]
        if replaces:
            Cx[r] = 0.0
            Db[r] = 0.0
        E[r, k] = 1.0
    if break_at is not None:
        b = sig[break_at]
        F[:, -1] = S[:, b]
        S[:, b] = 0.0
    out_rows = [sig[o] for o in outputs]

    def solve(Cx_, Db_, E_, extra=None):
        K = np.eye(N) - Db_ @ S
        rhs = [Cx_, Db_ @ F + E_] + ([extra] if extra is not None else [])
        try:
            sol = np.linalg.solve(K, np.hstack(rhs))
        except np.linalg.LinAlgError:
            raise LinearizationError("the linear algebraic equations of the diagram are singular "
                                     "(an algebraic loop whose gain is exactly 1)") from None
        return np.split(sol, np.cumsum([r.shape[1] for r in rhs])[:-1], axis=1)

    Gx, Ge = solve(Cx, Db, E)
    notes = []
    if dt is None:
        Acl = A + Bb @ S @ Gx
        Bcl = Bb @ (S @ Ge + F)
    else:
        # z side: one step of the sampled states from the instant's algebra
        Acl = np.zeros((n_tot, n_tot))
        Bcl = np.zeros((n_tot, n_e))
        dsl = slice(n_c, n_tot)
        Acl[dsl] = A[dsl] + Bb[dsl] @ S @ Gx
        Bcl[dsl] = Bb[dsl] @ (S @ Ge + F)
        if n_c:
            # continuous part between the instants: discrete outputs held at h
            P = np.zeros((N, len(discrete_rows)))
            Cc, Dc, Ec = Cx[:, :n_c].copy(), Db.copy(), E.copy()
            for k, r in enumerate(discrete_rows):
                Cc[r], Dc[r], Ec[r] = 0.0, 0.0, 0.0
                P[r, k] = 1.0
            Gxc, Gec, Ghc = solve(Cc, Dc, Ec, P)
            csl = slice(0, n_c)
            Abar = A[csl, csl] + Bb[csl] @ S @ Gxc
            Bbar = np.hstack([Bb[csl] @ (S @ Gec + F), Bb[csl] @ S @ Ghc])
            Phi, Gam = _zoh(Abar, Bbar, dt)
            Ge_part, Gh_part = Gam[:, :n_e], Gam[:, n_e:]
            H_x, H_e = Gx[discrete_rows], Ge[discrete_rows]
            Acl[csl] = Gh_part @ H_x
            Acl[csl, csl] += Phi
            Bcl[csl] = Ge_part + Gh_part @ H_e
            notes.append(f"the continuous part ({', '.join(m.name for m in cont)}) is discretised with a "
                         f"zero-order hold at T = {dt:g} s: exact at the sample instants when its inputs "
                         "are held between them (a step input is)")
    Ccl = Gx[out_rows]
    Dcl = Ge[out_rows]
    in_names, out_names = names or ([f"w{k}" for k in range(n_e)], [f"y{k}" for k in range(len(outputs))])
    return LinearModel(Acl, Bcl, Ccl, Dcl, dt, list(in_names), list(out_names), notes)


def linearize(model, input: str, output: str, *, loop_at: str | None = None, at: float | None = None,
              input_value: float | None = None) -> Linearization:
    """Linearize `model` (a gflow Model) from the signal `input` to `output`, optionally broken at loop_at."""
    plan = model.plan
    w = _signal(plan, input, "--input")
    y = _signal(plan, output, "--output")
    b = _signal(plan, loop_at, "--loop-at") if loop_at else None
    w_is_source = len(plan.checked.atoms[w[0]].info.inputs) == 0
    op = operating_point(model, w, at=at, input_value=input_value, input_replaces=w_is_source)
    models, problems = [], []
    for i in range(len(plan.checked.atoms)):
        try:
            models.append(block_model(plan, i, op))
        except LinearizationError as e:
            problems.append(str(e))
    if problems:
        raise LinearizationError("cannot linearize the diagram:\n  " + "\n  ".join(problems))
    in_name, out_name = signal_name(plan, w), signal_name(plan, y)
    closed = interconnect(plan, models, [(w, w_is_source)], [y], names=([in_name], [out_name]))
    loop = None
    if b is not None:
        b_name = signal_name(plan, b)
        opened = interconnect(plan, models, [(w, w_is_source)], [b], break_at=b,
                              names=([in_name, f"{b_name} (injected)"], [b_name]))
        loop = LinearModel(opened.A, opened.B[:, 1:], -opened.C, -opened.D[:, 1:], opened.dt,
                           [f"{b_name} (injected)"], [f"-{b_name}"], opened.notes)
    return Linearization(closed, loop, models, op, in_name, out_name, signal_name(plan, b) if b else None,
                         closed.dt)
