"""ODE solvers as data: Butcher tableaux and a Rosenbrock method, their steps, and step-size control.

How to add a method: define one ButcherTableau constant (it checks itself) and add it to
SOLVERS. Tests iterate SOLVERS: order conditions, convergence slope, step control.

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
from dataclasses import dataclass, field, replace

import numpy as np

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


SQRT_EPS = math.sqrt(np.finfo(float).eps)  # relative increment of the difference quotients
JAC_THRESHOLD = 1e-3  # |x_j| below which the increment stops shrinking: atol/rtol of the default tolerances


@dataclass(frozen=True)
class RosenbrockMethod:
    """A linearly implicit (Rosenbrock / W-) method for stiff systems: Shampine's modified Rosenbrock triple.

    One step from (t, y), F0 = f(t, y), with J ~ df/dx(t, y), T ~ df/dt(t, y) and W = I - h d J:

        k1 = W^-1 (F0 + h d T)
        F1 = f(t + h/2, y + h/2 k1)
        k2 = W^-1 (F1 - k1) + k1
        y_new = y + h k2                                          (order 2, L-stable)
        F2 = f(t + h, y_new)                                      (FSAL: the next step's F0)
        k3 = W^-1 (F2 - e32 (k2 - F1) - 2 (k1 - F0) + h d T)
        error estimate h/6 (k1 - 2 k2 + k3)                       (against a 3rd-order result)
        y(t + s h) = y + h [s (1 - s)/(1 - 2d) k1 + s (s - 2d)/(1 - 2d) k2]   (dense output)

    with d = 1/(2 + sqrt 2), e32 = 6 + sqrt 2. The second-order result is a W-method: it keeps
    its order with any approximation of J, which is therefore taken by forward differences,
    one column per state (increment sqrt(eps) max(|x_j|, jac_threshold), jac_threshold =
    atol/rtol of the run as MATLAB's numjac does), and T by a difference in t that never
    passes t_cap (backward there). A batch (x of shape (n, B)) perturbs row j of every
    column at once: J is (B, n, n).

    The estimate is the paper's, unfiltered: on y' = lambda y it tends to 1.6 |y| as h lambda ->
    -inf (the step's true error to 0), so a stiff transient is resolved as long as it is above
    the tolerance. Shampine's filter W^-1 (estimate) (Hairer & Wanner II, IV.8 (8.20); scipy's
    Radau) tracks that error within 0.74-1.14 for every real h lambda <= 0, but measured on
    Robertson's kinetics it let the global error reach 10-190 times the tolerance (0.4 times
    unfiltered), for 1.4-3.5 times fewer steps: not taken.

    K = [F0, k1, k2, k3, F2]: weights, err_weights and P index it.
    Reference: L. F. Shampine & M. W. Reichelt, The MATLAB ODE Suite, SIAM J. Sci. Comput. 18
    (1997) 1-22, sec. 4.1 (MATLAB's ode23s and its interpolant ntrp23s).
    """

    name: str
    d: float
    e32: float
    order: int = 2
    err_order: int = 2
    jac_threshold: float = JAC_THRESHOLD
    doc: str = ""
    fsal = True
    adaptive = True
    stages = 3  # linear solves (k1, k2, k3); the derivative evaluations: evals_per_step
    P: np.ndarray = field(init=False, repr=False, compare=False)
    weights: tuple = field(init=False, repr=False, compare=False)
    err_weights: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        d = self.d
        if not 0.0 < d < 0.5:
            raise ValueError(f"{self.name}: d must lie in (0, 1/2); got {d}")
        e = 1.0 / (1.0 - 2.0 * d)
        # over K = [F0, k1, k2, k3, F2] (index in K, weight) as ButcherTableau's: x_new = x + h k2,
        # error h/6 (k1 - 2 k2 + k3); P: one row per entry of K, the coefficients of s and s^2
        object.__setattr__(self, "weights", ((2, 1.0),))
        object.__setattr__(self, "err_weights", ((1, 1.0 / 6.0), (2, -1.0 / 3.0), (3, 1.0 / 6.0)))
        object.__setattr__(self, "P", np.array([[0.0, 0.0], [e, -e], [-2.0 * d * e, e], [0.0, 0.0], [0.0, 0.0]]))

    def evals_per_step(self, n_x: int) -> int:
        """Derivative evaluations one step adds (F0 is given): n_x for J, one for T, F1 and F2."""
        return n_x + 3

    def with_tolerances(self, rtol: float, atol: float) -> "RosenbrockMethod":
        """The method as a run with these tolerances uses it: the Jacobian's increments scale with atol/rtol."""
        threshold = atol / rtol
        return self if threshold == self.jac_threshold else replace(self, jac_threshold=threshold)

    def stage_points(self, t: float, x, h: float, K, t_cap: float = math.inf) -> list:
        """The (t, x) points of F0, F1 and F2 (the Jacobian's probes cannot end a run: see _jacobian)."""
        return [(t, x), (min(t + 0.5 * h, t_cap), x + (0.5 * h) * K[1]), (min(t + h, t_cap), x + h * K[2])]

    def make_step(self):
        """The step function step(f, t, x, h, k1, t_cap) -> (x_new, [F0, k1, k2, k3, F2]) of this method."""
        d, e32, threshold = self.d, self.e32, self.jac_threshold

        def step(f, t, x, h, F0, t_cap=math.inf):
            hd = h * d
            J = _jacobian(f, t, x, F0, threshold)
            # df/dt by a difference in t small against t and h; backward where forward would pass t_cap
            dt = (t + min(SQRT_EPS * max(abs(t), abs(t + h)), h)) - t
            if t + dt <= t_cap:
                hdT = (f(t + dt, x) - F0) * (hd / dt)
            else:
                dt = t - (t - dt)
                hdT = (F0 - f(t - dt, x)) * (hd / dt)
            # W^-1 once, applied three times: for the few states of a diagram cheaper than three solves
            Wi = _inverse(np.eye(x.shape[0]) - hd * J)
            k1 = _apply(Wi, F0 + hdT)
            ti = t + 0.5 * h
            F1 = f(ti if ti < t_cap else t_cap, x + (0.5 * h) * k1)
            k2 = _apply(Wi, F1 - k1) + k1
            x_new = x + h * k2
            ti = t + h
            F2 = f(ti if ti < t_cap else t_cap, x_new)
            k3 = _apply(Wi, F2 - e32 * (k2 - F1) - 2.0 * (k1 - F0) + hdT)
            return x_new, [F0, k1, k2, k3, F2]

        step.tab = self  # type: ignore[attr-defined]
        return step


def _jacobian(f, t: float, x, fx, threshold: float):
    """df/dx at (t, x) by forward differences, fx = f(t, x): (n, n), or (B, n, n) for a batch x of shape (n, B)."""
    n = x.shape[0]
    # exact increments: (x + dx) - x is what the difference quotient divides by
    dx = (x + SQRT_EPS * np.maximum(np.abs(x), threshold)) - x
    single = x.ndim == 1
    J = np.empty((n, n) if single else (x.shape[1], n, n))
    for j in range(n):
        xj = x.copy()
        xj[j] += dx[j]  # a batch: row j of every variant at once
        col = (f(t, xj) - fx) / dx[j]
        if single:
            J[:, j] = col
        else:
            J[:, :, j] = col.T
    if not math.isfinite(float(J.sum())):
        # a probe left f's domain (a root or a log just past the solution), or a failed variant of a batch:
        # that entry tells nothing, and a W-method keeps its order with any J, so it is taken as 0
        J = np.where(np.isfinite(J), J, 0.0)
    return J


def _inverse(W):
    """W^-1 of one matrix or of a stack (B, n, n); NaN where W is singular, so the step is rejected and
    retried with another h (W = I - h d J is singular only where h d lambda = 1 for an eigenvalue of J)."""
    try:
        return np.linalg.inv(W)
    except np.linalg.LinAlgError:
        if W.ndim == 2:
            return np.full_like(W, np.nan)
        out = np.full_like(W, np.nan)
        for b in range(W.shape[0]):
            try:
                out[b] = np.linalg.inv(W[b])
            except np.linalg.LinAlgError:
                pass  # left NaN: this variant's step is rejected
        return out


def _apply(Wi, r):
    """Wi r for one system (r of shape (n,)) or each variant's (Wi (B, n, n), r (n, B))."""
    if r.ndim == 1:
        return Wi.dot(r)
    return np.einsum("bij,jb->ib", Wi, r)


ROSENBROCK23 = RosenbrockMethod(
    "rosenbrock23", d=1.0 / (2.0 + math.sqrt(2.0)), e32=6.0 + math.sqrt(2.0),
    doc="Shampine's modified Rosenbrock (W-) method, order 2 with a 3rd-order error estimate, "
        "L-stable, FSAL, adaptive; linearly implicit: a finite-difference Jacobian (n_x + 3 "
        "derivative evaluations and 3 linear solves a step). For stiff loops, where a fast mode "
        "(a derivative filter, a fast actuator or sensor lag) limits every explicit method's step; "
        "at loose to moderate tolerances. MATLAB's ode23s. Reference: Shampine & Reichelt, "
        "SIAM J. Sci. Comput. 18 (1997) 1-22.")

SOLVERS: dict[str, ButcherTableau | RosenbrockMethod] = {
    t.name: t for t in (EULER, HEUN, RK4, RK23, RK45, ROSENBROCK23)}


def _combine(ks, coefs, h):
    acc = None
    for j, w in coefs:
        term = ks[j] * (h * w)
        acc = term if acc is None else acc + term
    return acc


def _stepper_source(tab: ButcherTableau) -> str:
    """The code of one step of tab with its coefficients folded in (non-zero ones only)."""
    def combo(coefs):
        return " + ".join(f"k{j + 1} * (h * {w!r})" for j, w in coefs)
    lines = ["def step(f, t, x, h, k1, t_cap):"]
    xi = "x"
    for i, (ci, coefs) in enumerate(tab.rows, start=2):
        xi = f"x + ({combo(coefs)})" if coefs else "x"
        lines.append(f"    ti = t + {ci!r} * h")
        lines.append(f"    x{i} = {xi}")
        lines.append(f"    k{i} = f(ti if ti < t_cap else t_cap, x{i})")
    ks = ", ".join(f"k{j}" for j in range(1, tab.stages + 1))
    if tab.fsal:
        lines.append(f"    return x{tab.stages}, [{ks}]")
    else:
        lines.append(f"    return x + ({combo(tab.weights)}), [{ks}]")
    return "\n".join(lines) + "\n"


def float_stepper_source(tab: ButcherTableau, n: int, rtol: float, atol: float) -> str:
    """One step of tab for n states in Python floats, unrolled per state, the error norm included.

    step(t, x, h, k1, t_cap) -> (x_new, stages, err): F(t, q0, ..., q<n-1>) is the system's
    right-hand side on floats (a single run's fused code), the stages come back as arrays for
    the dense output and FSAL, err is the RMS norm of error_norm (None for fixed-step methods).
    The same operations in the same order as _stepper_source and error_norm, on floats: for
    the few states of a diagram several times cheaper than numpy's per-call cost.
    """
    def combo(coefs, c):
        return " + ".join(f"k{j + 1}_{c} * hw{j + 1}_{tag}" for j, _ in coefs) if coefs else "0.0"
    qs = lambda name: ", ".join(f"{name}_{c}" for c in range(n)) + ","  # noqa: E731
    lines = ["def step(t, x, h, k1, t_cap):", f"    {qs('x')} = x.tolist()", f"    {qs('k1')} = k1.tolist()"]
    for i, (ci, coefs) in enumerate(tab.rows, start=2):
        tag = f"s{i}"
        for j, w in coefs:
            lines.append(f"    hw{j + 1}_{tag} = h * {w!r}")
        args = ", ".join(f"x_{c} + ({combo(coefs, c)})" if coefs else f"x_{c}" for c in range(n))
        if tab.fsal and i == tab.stages:
            lines += [f"    n_{c} = x_{c} + ({combo(coefs, c)})" for c in range(n)]
            args = ", ".join(f"n_{c}" for c in range(n))
        lines.append(f"    ti = t + {ci!r} * h")
        lines.append(f"    {qs(f'k{i}')} = F(ti if ti < t_cap else t_cap, {args})")
    if not tab.fsal:
        tag = "b"
        for j, w in tab.weights:
            lines.append(f"    hw{j + 1}_{tag} = h * {w!r}")
        lines += [f"    n_{c} = x_{c} + ({combo(tab.weights, c)})" for c in range(n)]
    stages = ", ".join(["k1"] + [f"array(({qs(f'k{j}')}), float)" for j in range(2, tab.stages + 1)])
    out = f"array(({qs('n')}), float)"
    if not tab.adaptive:
        lines.append(f"    return {out}, [{stages}], None")
        return "\n".join(lines) + "\n"
    tag = "e"
    for j, w in tab.err_weights:
        lines.append(f"    hw{j + 1}_{tag} = h * {w!r}")
    for c in range(n):
        lines.append(f"    e_{c} = {combo(tab.err_weights, c)}")
        # atol + rtol * max(|x|, |x_new|), a NaN kept as np.maximum keeps it
        lines.append(f"    a_{c} = abs(x_{c})")
        lines.append(f"    b_{c} = abs(n_{c})")
        lines.append(f"    r_{c} = e_{c} / ({atol!r} + {rtol!r} * (a_{c} if a_{c} > b_{c} else b_{c}))")
    total = " + ".join(f"r_{c} * r_{c}" for c in range(n))
    lines.append(f"    return {out}, [{stages}], sqrt(({total}) / {n})")
    return "\n".join(lines) + "\n"


_STEPPERS: dict[str, object] = {}


def rk_step(f, t: float, x, h: float, tab: ButcherTableau, k1, t_cap: float = np.inf):
    """One step of tab (any method of SOLVERS) from (t, x) with first stage k1 = f(t, x); returns (x_new, stages).

    stages is a new list (k1, k2, ...), so a rejected step leaves the caller's k1 intact; for
    FSAL methods its last entry is f(t+h, x_new), reused as the next step's k1. No stage is
    evaluated after t_cap: a step that ends on a source's discontinuity passes the instant
    just before it, so it integrates the signal's left limit and the jump starts the next step.

    The step is straight-line code generated once per tableau from its non-zero coefficients
    (the tableau stays the only source of the method); see _stepper_source.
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
            exec(compile(_stepper_source(tab), f"<gflow rk step: {tab.name}>", "exec"), ns)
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
