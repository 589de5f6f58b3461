"""A linearly implicit solver for stiff loops: Shampine's modified Rosenbrock triple (MATLAB's ode23s) and its step."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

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
    the tolerance (docs/performance.md: why Shampine's filtered estimate is not used).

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
