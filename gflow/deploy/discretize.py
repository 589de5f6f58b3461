"""Continuous blocks of a deployed diagram made discrete at the deployed rate, by a stated method.

A linear continuous block (a PID with its filtered derivative, a lead-lag, a transfer
function, ...) is discretized from its `linearize()` (A, B, C, D) with
scipy.signal.cont2discrete at the tick T:

- tustin (the default): the bilinear map s = 2/T (z - 1)/(z + 1), stable for stable blocks
  at any rate, no warping correction (the paper's loop sits far below the Nyquist rate);
- zoh: exact for inputs held over each tick;
- backward_euler: s = (1 - 1/z)/T, as gflow's own sampled PID.

The result is the discrete state-space form x[k+1] = Ad x[k] + Bd u[k], y[k] = Cd x[k] + Dd u[k],
written as kernel statements (gflow.codegen.linear: `dx<i>` there is the next state x<i>[k+1])
with the literal writer the emitter gives, which puts every number into the gf_param table
(so a changed gain is a re-discretization and a write of the changed slots, no rebuild).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import cont2discrete

from ..codegen import linear
from ..codegen.form import Kernel
from ..settings import DISCRETIZE, SimSettings

METHODS = DISCRETIZE  # the diagram's `simulation: discretize:` (gflow.settings), tustin by default
DEFAULT = SimSettings().discretize
_SCIPY = {"tustin": "bilinear", "zoh": "zoh", "backward_euler": "backward_diff"}


class NotDiscretizable(ValueError):
    """A continuous block that has no discrete form here; the message says why."""


@dataclass(frozen=True)
class Discrete:
    """A block's discrete state-space form at period T, and how it was made."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    T: float
    method: str

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    @property
    def feedthrough(self) -> bool:
        return bool(np.any(self.D != 0.0))

    def kernel(self, w) -> Kernel:
        """Output statements y = Cd x + Dd u and next-state statements (as `dx<i>`) x<i>[k+1] = Ad x + Bd u."""
        return linear.statements(self.A, self.B, self.C, self.D, w)


def rate_text(rate_hz: float) -> str:
    """1000 -> '1 kHz', 250 -> '250 Hz'."""
    if rate_hz >= 1000 and rate_hz % 1000 == 0:
        return f"{rate_hz / 1000:g} kHz"
    return f"{rate_hz:g} Hz"


def state_space(block, p) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The block's (A, B, C, D) as 2-D float arrays (NotDiscretizable when it has none)."""
    try:
        A, B, C, D = (np.atleast_2d(np.asarray(M, dtype=float)) for M in block.linearize(p)[:4])
    except (NotImplementedError, TypeError, ValueError) as e:
        raise NotDiscretizable(f"it has no linear state-space form ({e})") from None
    n = A.shape[0] if A.size else 0
    q, m = D.shape
    return A.reshape(n, n), B.reshape(n, m), C.reshape(q, n), D


def discretize(block, p, T: float, method: str = DEFAULT) -> Discrete:
    """The block's continuous linear form discretized at period T by method (one of METHODS)."""
    if method not in METHODS:
        raise ValueError(f"unknown discretization method {method!r}: one of {', '.join(METHODS)}")
    if block.mode_count(p):
        raise NotDiscretizable("it switches between modes (an integrator clamped at a limit), which its linear "
                               "form leaves out")
    if block.output_limits(p) is not None:
        raise NotDiscretizable("its output limits and anti-windup are not in its linear form")
    A, B, C, D = state_space(block, p)
    Ad, Bd, Cd, Dd, _ = cont2discrete((A, B, C, D), T, method=_SCIPY[method])
    return Discrete(np.asarray(Ad), np.asarray(Bd), np.asarray(Cd), np.asarray(Dd), T, method)


def sampled(block, p, T: float) -> Discrete:
    """A sampled linear block running at period T: its own discrete (A, B, C, D), as it is."""
    if block.output_limits(p) is not None:
        raise NotDiscretizable("its output limits are not in its linear form")
    return Discrete(*state_space(block, p), T, "its own discrete form")


def summary(name: str, d: Discrete, rate_hz: float, continuous: bool = True) -> str:
    """'pid: continuous, 2 states, discretized by tustin at 1 kHz'."""
    s = "state" if d.n_states == 1 else "states"
    if not continuous and not d.n_states:
        return f"{name}: sampled at {rate_text(rate_hz)}, no state"
    if not continuous:
        return f"{name}: sampled, {d.n_states} {s}, {d.method} at {rate_text(rate_hz)}"
    return f"{name}: continuous, {d.n_states} {s}, discretized by {d.method} at {rate_text(rate_hz)}"
