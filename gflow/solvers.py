"""ODE solvers as data: Butcher tableaux (and a Rosenbrock method), their steps, dense output and step-size control.

How to add a method: define one ButcherTableau constant (it checks itself) and add it to
SOLVERS. Tests iterate SOLVERS: order conditions, convergence slope, step control. An
embedded pair (b_err, err_order) makes it adaptive: StepController then controls its steps
from the error estimate; without one, FixedStep steps it on its grid.

What the simulation loop asks of a method (ButcherTableau and RosenbrockMethod both give it):
name, order, err_order, adaptive, fsal, stepper(method) -> step(f, t, x, h, k1, t_cap) ->
(x_new, K) with K[0] = f(t, x) (and K[-1] = f(t + h, x_new) when fsal), err_weights over K
(error_norm), P over K or None (dense_output), weights (x_new over K), stage_points(t, x, h, K,
t_cap) (where the step evaluated f, to find where a NaN came from), evals_per_step(n_x)
(derivative evaluations a step adds to nfev) and with_tolerances(rtol, atol) (the method as a
run with those tolerances uses it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .rkcode import float_stepper_source, stepper_source
from .rosenbrock import ROSENBROCK23, RosenbrockMethod

__all__ = ["ButcherTableau", "RosenbrockMethod", "SOLVERS", "EULER", "HEUN", "RK4", "RK23", "RK45", "ROSENBROCK23",
           "StepController", "FixedStep", "DenseStep", "ACCEPT", "REJECT", "FORCED", "SAFETY", "MIN_FACTOR",
           "MAX_FACTOR", "rk_step", "stepper", "float_stepper_source", "error_norm", "step_factor", "dense_output",
           "hermite"]

# Step-size control (Hairer, Norsett & Wanner, Solving ODEs I, II.4; as scipy's rk.py)
SAFETY = 0.9
MIN_FACTOR = 0.2
MAX_FACTOR = 5.0


@dataclass(frozen=True)
class ButcherTableau:
    """An explicit Runge-Kutta method: c (nodes), a (strictly lower triangular), b (weights).

    b_err, when given, are the weights of the embedded lower-order solution: the local
    error estimate is h * sum((b - b_err) * k). fsal: the last stage is f(t+h, y_new), so
    the next step reuses it as its first stage. dense, when given, is the method's own
    continuous extension: one row per stage, the coefficients of theta, theta^2, ... in
    x(t + theta h) = x + h sum_j k_j (row_j . powers of theta); without it dense output is
    the cubic Hermite interpolant of the step's end points.
    """

    name: str
    a: tuple
    b: tuple
    c: tuple
    order: int
    b_err: tuple | None = None
    err_order: int | None = None
    fsal: bool = False
    dense: tuple | None = None
    doc: str = ""
    A: np.ndarray = field(init=False, repr=False, compare=False)
    B: np.ndarray = field(init=False, repr=False, compare=False)
    E: np.ndarray | None = field(init=False, repr=False, compare=False)
    rows: tuple = field(init=False, repr=False, compare=False)      # ((c_i, ((j, a_ij), ...)), ...) i >= 1
    weights: tuple = field(init=False, repr=False, compare=False)   # ((j, b_j), ...) non-zero
    err_weights: tuple = field(init=False, repr=False, compare=False)
    P: np.ndarray | None = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        s = len(self.b)
        a = np.zeros((s, s))
        for i, row in enumerate(self.a):
            if len(row) > i:
                raise ValueError(f"{self.name}: a must be strictly lower triangular (row {i})")
            a[i, :len(row)] = row
        c = np.asarray(self.c, dtype=float)
        if len(c) != s:
            raise ValueError(f"{self.name}: c and b differ in length")
        if not np.allclose(a.sum(axis=1), c, atol=1e-14):
            raise ValueError(f"{self.name}: row sums of a must equal c")
        if not np.isclose(sum(self.b), 1.0, atol=1e-14):
            raise ValueError(f"{self.name}: weights b must sum to 1")
        if self.b_err is not None:
            if len(self.b_err) != s or not np.isclose(sum(self.b_err), 1.0, atol=1e-14):
                raise ValueError(f"{self.name}: b_err must have {s} weights summing to 1")
            if self.err_order is None:
                raise ValueError(f"{self.name}: an embedded pair needs err_order")
        if self.fsal and not (np.allclose(a[-1], self.b) and c[-1] == 1.0):
            raise ValueError(f"{self.name}: FSAL needs the last row of a equal to b and c = 1")
        P = None
        if self.dense is not None:
            P = np.asarray(self.dense, dtype=float)
            if P.ndim != 2 or P.shape[0] != s or not np.allclose(P.sum(axis=1), self.b, atol=1e-12):
                raise ValueError(f"{self.name}: dense needs {s} rows that sum to b at theta = 1")
        object.__setattr__(self, "P", P)
        object.__setattr__(self, "A", a)
        object.__setattr__(self, "B", np.asarray(self.b, dtype=float))
        object.__setattr__(self, "E", None if self.b_err is None
                           else np.asarray(self.b, dtype=float) - np.asarray(self.b_err, dtype=float))
        # the non-zero coefficients only: what one step actually computes
        object.__setattr__(self, "rows", tuple(
            (float(c[i]), tuple((j, float(a[i, j])) for j in range(i) if a[i, j] != 0.0)) for i in range(1, s)))
        object.__setattr__(self, "weights", tuple((j, float(w)) for j, w in enumerate(self.b) if w != 0.0))
        object.__setattr__(self, "err_weights", () if self.E is None else
                           tuple((j, float(w)) for j, w in enumerate(self.E) if w != 0.0))

    @property
    def stages(self) -> int:
        return len(self.b)

    @property
    def adaptive(self) -> bool:
        return self.b_err is not None

    def evals_per_step(self, n_x: int) -> int:
        """Derivative evaluations one step adds (k1 is given): one per further stage."""
        return self.stages - 1

    def with_tolerances(self, rtol: float, atol: float) -> "ButcherTableau":
        return self  # an explicit step does not depend on them

    def stage_points(self, t: float, x, h: float, K, t_cap: float = math.inf) -> list:
        """The (t, x) points a step with stages K evaluated f at, in order (to find where a NaN came from)."""
        points = [(t, x)]
        for n, (ci, coefs) in enumerate(self.rows, start=1):
            if n >= len(K):
                break
            xi = x + sum(h * w * K[j] for j, w in coefs) if coefs else x
            points.append((min(t + ci * h, t_cap), xi))
        return points


EULER = ButcherTableau(
    "euler", a=((),), b=(1.0,), c=(0.0,), order=1,
    doc="Explicit (forward) Euler, order 1, 1 stage. Cheapest and least accurate; stable only "
        "for h*|lambda| well inside the unit disc around -1. Reference: Hairer I, II.1.")

HEUN = ButcherTableau(
    "heun", a=((), (1.0,)), b=(0.5, 0.5), c=(0.0, 1.0), order=2,
    doc="Heun's method (explicit trapezoid), order 2, 2 stages. Reference: Hairer I, II.1.")

RK4 = ButcherTableau(
    "rk4", a=((), (0.5,), (0.0, 0.5), (0.0, 0.0, 1.0)), b=(1 / 6, 1 / 3, 1 / 3, 1 / 6),
    c=(0.0, 0.5, 0.5, 1.0), order=4,
    doc="The classical Runge-Kutta method, order 4, 4 stages: the usual fixed-step choice "
        "for smooth problems and for real-time runs. Reference: Hairer I, II.1.")

RK23 = ButcherTableau(
    "rk23", a=((), (0.5,), (0.0, 0.75), (2 / 9, 1 / 3, 4 / 9)),
    b=(2 / 9, 1 / 3, 4 / 9, 0.0), c=(0.0, 0.5, 0.75, 1.0), order=3,
    b_err=(7 / 24, 1 / 4, 1 / 3, 1 / 8), err_order=2, fsal=True,
    dense=((1.0, -4 / 3, 5 / 9), (0.0, 1.0, -2 / 3), (0.0, 4 / 3, -8 / 9), (0.0, -1.0, 1.0)),
    doc="Bogacki-Shampine 3(2), FSAL (3 new stages per step), adaptive: for loose tolerances "
        "and mildly stiff or non-smooth (saturating) loops; LabVIEW's and MATLAB's ode23. "
        "Reference: Bogacki & Shampine, Appl. Math. Lett. 2 (1989) 321-325.")

RK45 = ButcherTableau(
    "rk45",
    a=((),
       (1 / 5,),
       (3 / 40, 9 / 40),
       (44 / 45, -56 / 15, 32 / 9),
       (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
       (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656),
       (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84)),
    b=(35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84, 0.0),
    c=(0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0), order=5,
    b_err=(5179 / 57600, 0.0, 7571 / 16695, 393 / 640, -92097 / 339200, 187 / 2100, 1 / 40),
    err_order=4, fsal=True,
    # Shampine's 4th-order continuous extension (Math. Comp. 46 (1986) 135-150), as in scipy's RK45
    dense=((1.0, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432),
           (0.0, 0.0, 0.0, 0.0),
           (0.0, 131558114200 / 32700410799, -68118460800 / 10900136933, 87487479700 / 32700410799),
           (0.0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072),
           (0.0, 127303824393 / 49829197408, -318862633887 / 49829197408, 701980252875 / 199316789632),
           (0.0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844),
           (0.0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423)),
    doc="Dormand-Prince 5(4), FSAL (6 new stages per step), adaptive: the default choice for "
        "smooth problems at moderate to tight tolerances; MATLAB's ode45, scipy's RK45. "
        "Reference: Dormand & Prince, J. Comp. Appl. Math. 6 (1980) 19-26.")


SOLVERS: dict[str, ButcherTableau | RosenbrockMethod] = {
    t.name: t for t in (EULER, HEUN, RK4, RK23, RK45, ROSENBROCK23)}


def _combine(ks, coefs, h):
    acc = None
    for j, w in coefs:
        term = ks[j] * (h * w)
        acc = term if acc is None else acc + term
    return acc


_STEPPERS: dict[str, object] = {}


def rk_step(f, t: float, x, h: float, tab: ButcherTableau, k1, t_cap: float = np.inf):
    """One step of tab (any method of SOLVERS) from (t, x) with first stage k1 = f(t, x); returns (x_new, stages).

    stages is a new list (k1, k2, ...), so a rejected step leaves the caller's k1 intact; for
    FSAL methods its last entry is f(t+h, x_new), reused as the next step's k1. No stage is
    evaluated after t_cap: a step that ends on a source's discontinuity passes the instant
    just before it, so it integrates the signal's left limit and the jump starts the next step.

    The step is straight-line code generated once per tableau from its non-zero coefficients
    (the tableau stays the only source of the method); see rkcode.stepper_source.
    """
    return stepper(tab)(f, t, x, h, k1, t_cap)


def stepper(tab: ButcherTableau | RosenbrockMethod):
    """The step function of tab, step(f, t, x, h, k1, t_cap) -> (x_new, stages), made once: a
    tableau's generated from its coefficients, a Rosenbrock method's from its constants."""
    step = _STEPPERS.get(tab.name)
    if step is None or step.tab is not tab:  # type: ignore[attr-defined]
        if isinstance(tab, RosenbrockMethod):
            step = tab.make_step()
        else:
            ns: dict = {}
            exec(compile(stepper_source(tab), f"<gflow rk step: {tab.name}>", "exec"), ns)
            step = ns["step"]
            step.tab = tab  # type: ignore[attr-defined]
        _STEPPERS[tab.name] = step
    return step


def error_norm(tab: ButcherTableau, ks, h: float, x, x_new, rtol: float, atol: float, axis=None):
    """RMS norm of the local error estimate in units of atol + rtol*max(|x|, |x_new|).

    axis=None: one norm over all states; axis=0: one norm per variant of a batch (n, B).
    """
    err = _combine(ks, tab.err_weights, h)
    scale = atol + rtol * np.maximum(np.abs(x), np.abs(x_new))
    r = err / scale
    if axis is None:
        # r.dot(r) on the flat vector: one call instead of np.mean's several (hot path)
        return math.sqrt(float(r.ravel().dot(r.ravel())) / r.size) if r.size else 0.0
    return np.sqrt(np.mean(r * r, axis=axis))


def step_factor(err: float, err_order: int) -> float:
    """How much to scale the step after an error norm err (1 = exactly at tolerance)."""
    if err == 0.0:
        return MAX_FACTOR
    return min(MAX_FACTOR, max(MIN_FACTOR, SAFETY * err ** (-1.0 / (err_order + 1))))


# a controller's verdict on a trial step (FORCED: accepted at min_step with its error too large)
ACCEPT, REJECT, FORCED = 0, 1, 2


class StepController:
    """Step-size control of an adaptive method: error norm, accept or reject, the next step.

    The error is measured in units of atol + rtol*|x| (error_norm; a batch: its worst running
    variant's). A step with a norm <= 1 is accepted, a larger one rejected and retried shorter;
    the next step is the last one scaled by step_factor (SAFETY, exponent -1/(err_order + 1),
    between MIN_FACTOR and MAX_FACTOR), never below min_step nor above max_step. At min_step a
    step whose error is still too large is accepted and counted (FORCED), as LabVIEW does.

        control = StepController(tab, rtol, atol, min_step, max_step, tol)
        n = control.start(f, t0, x0, f0, first)   # the first step; n: evaluations of f it took
        h, clamped = control.propose(t, t_event)  # clamped: the step ends on the event at t_event
        verdict = control.judge(control.error(K, h, x, x_new), h, clamped)   # ACCEPT, REJECT, FORCED
    """

    adaptive = True

    def __init__(self, tab, rtol: float, atol: float, min_step: float, max_step: float, tol: float, alive=None):
        self.tab, self.rtol, self.atol = tab, rtol, atol
        self.min_step, self.max_step, self.tol = min_step, max_step, tol
        self.alive = alive  # a batch: the variants still running (the others are left out of the error)
        self.h = max_step

    def start(self, f, t0: float, x, f0, first: float | None = None) -> int:
        """Set the first step: `first` when given, else Hairer's estimate (Solving ODEs I, II.4;
        scipy's select_initial_step) from f0 = f(t0, x) and one more evaluation. Returns the
        evaluations of f it took."""
        lo, hi = self.min_step, self.max_step
        if first:
            self.h = min(first, hi)
            return 0
        if x.size == 0:
            self.h = hi
            return 0
        scale = self.atol + self.rtol * np.abs(x)
        d0 = float(np.sqrt(np.mean((x / scale) ** 2)))
        d1 = float(np.sqrt(np.mean((f0 / scale) ** 2)))
        h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
        h0 = min(h0, hi)
        if not h0 > 0:  # f0 overflowed to inf: the smallest step, whose state check then names the block
            self.h = float(lo)
            return 0
        f1 = f(t0 + h0, x + h0 * f0)
        d2 = float(np.sqrt(np.mean(((f1 - f0) / scale) ** 2))) / h0
        if not math.isfinite(d2):
            self.h = float(max(min(h0, hi), lo))
            return 1
        if d1 <= 1e-15 and d2 <= 1e-15:
            h1 = max(1e-6, h0 * 1e-3)
        else:
            h1 = (0.01 / max(d1, d2)) ** (1.0 / (self.tab.err_order + 1))
        self.h = float(min(max(min(100 * h0, h1), lo), hi))
        return 1

    def propose(self, t: float, t_event: float) -> tuple[float, bool]:
        """The trial step from t and whether it ends on the event at t_event (landed on when within
        reach; two even steps rather than one and a sliver when it is just beyond)."""
        h = min(self.h, self.max_step)
        if t + h >= t_event - self.tol:
            return t_event - t, True
        if t + 2 * h > t_event and t_event - t >= 2 * self.min_step:
            h = 0.5 * (t_event - t)
        return h, False

    def error(self, K, h: float, x, x_new) -> float:
        """The error norm of a trial step (a batch: the worst running variant's)."""
        if self.alive is None:
            return error_norm(self.tab, K, h, x, x_new, self.rtol, self.atol)
        e = error_norm(self.tab, K, h, x, x_new, self.rtol, self.atol, axis=0)[self.alive]
        return float(e.max()) if e.size else 0.0

    def judge(self, err: float, h: float, clamped: bool) -> int:
        """ACCEPT, REJECT or FORCED for a trial step h with error norm err (NaN: a step that left the
        domain, shrunk as much as allowed); sets the next step. A clamped step (shortened to land
        on an event) does not shrink the step after it."""
        if not err <= 1.0:  # also catches NaN
            if h > self.min_step * (1 + 1e-9):
                factor = step_factor(err, self.tab.err_order) if math.isfinite(err) else MIN_FACTOR
                self.h = max(h * factor, self.min_step)
                return REJECT
            verdict = FORCED if math.isfinite(err) else ACCEPT
        else:
            verdict = ACCEPT
        factor = step_factor(err, self.tab.err_order) if math.isfinite(err) else 1.0
        h_next = max(self.h, h * factor) if clamped else h * factor
        self.h = min(max(h_next, self.min_step), self.max_step)
        return verdict


class FixedStep:
    """A fixed-step method's steps: on the grid t0 + j step (from j, never accumulated), ending early on events.

    The same interface as StepController: every step is accepted; one that ends on an event
    before the next grid point is off the grid, and the grid point is still taken after it.
    """

    adaptive = False

    def __init__(self, t0: float, step: float, tol: float):
        self.t0, self.step, self.tol = t0, step, tol
        self.j = 0  # the grid point reached
        self.on_grid = False

    def start(self, f, t0: float, x, f0, first: float | None = None) -> int:
        return 0

    def propose(self, t: float, t_event: float) -> tuple[float, bool]:
        t_grid = self.t0 + (self.j + 1) * self.step
        if t_grid <= t_event + self.tol:
            self.on_grid = True
            return t_grid - t, abs(t_grid - t_event) <= self.tol
        self.on_grid = False
        return t_event - t, True

    def judge(self, err, h: float, clamped: bool) -> int:
        if self.on_grid:
            self.j += 1
        return ACCEPT


class DenseStep:
    """An accepted step (t0, x0) -> (t1, x1) with stages K as the method took it, and its state inside (dense output).

    One object serves a whole run: of() sets it to the step just taken; the slope at the
    step's end, when the interpolant needs it, is computed once per step.
    """

    __slots__ = ("tab", "f", "slope_in_K", "t0", "x0", "h", "t1", "x1", "K", "t_cap", "f1")

    def __init__(self, tab, f):
        self.tab, self.f = tab, f
        self.slope_in_K = tab.fsal or tab.P is not None  # f at the end: the last stage, or unused

    def of(self, t0: float, x0, h: float, t1: float, x1, K, t_cap: float) -> "DenseStep":
        self.t0, self.x0, self.h, self.t1, self.x1, self.K, self.t_cap = t0, x0, h, t1, x1, K, t_cap
        self.f1 = None
        return self

    def end_slope(self):
        if self.f1 is None:
            self.f1 = self.K[-1] if self.slope_in_K else self.f(min(self.t1, self.t_cap), self.x1)
        return self.f1

    def at(self, t: float):
        """The state at t inside the step."""
        return dense_output(self.tab, self.t0, self.x0, self.t1, self.x1, self.K, self.end_slope(), t)


def dense_output(tab: ButcherTableau, t0: float, x0, t1: float, x1, ks, f1, t: float):
    """The state at t inside the accepted step t0 -> t1 (stages ks): the method's own
    interpolant when it has one, else cubic Hermite (f1 = f(t1, x1); unused otherwise)."""
    if tab.P is None:
        return hermite(t0, x0, ks[0], t1, x1, f1, t)
    h = t1 - t0
    theta = (t - t0) / h
    powers, p = [], 1.0
    for _ in range(tab.P.shape[1]):
        p *= theta
        powers.append(p)
    w = tab.P.dot(powers) * h
    # one contraction over the stages (one run: (s,) @ (s, n); a batch: over (s, n, B)), not s array updates
    if np.ndim(x0) == 1:
        return x0 + w.dot(np.array(ks))
    return x0 + np.tensordot(w, ks, axes=1)


def hermite(t0: float, x0, f0, t1: float, x1, f1, t: float):
    """Cubic Hermite interpolation of the state inside an accepted step (dense output)."""
    h = t1 - t0
    s = (t - t0) / h
    s2 = s * s
    s3 = s2 * s
    h00 = 2 * s3 - 3 * s2 + 1
    h10 = s3 - 2 * s2 + s
    h01 = -2 * s3 + 3 * s2
    h11 = s3 - s2
    return h00 * x0 + h10 * h * f0 + h01 * x1 + h11 * h * f1
