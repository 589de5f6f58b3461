"""Discrete (sampled) linear blocks: unit delay, zero-order hold, transfer function, state space, integrator.

Each block runs at its sample hits t_k = offset + k * sample_time: the output is computed
at the hit from the state and (when the block has direct feedthrough) the current input,
held until the next hit, and the state is then advanced: x[k+1] = f(x[k], u[k]).
`linearize` returns the discrete-time matrices x[k+1] = A x[k] + B u[k],
y[k] = C x[k] + D u[k]; their period is the block's `timing(p)[0]`.
"""

from __future__ import annotations

import numpy as np

from gflow.block import Block, Icon, Param, Port
from gflow.kernel import Kernel, KernelMethods
from gflow.notation import frac, num, poly, text
from gflow.params import FLOAT, OPT_FLOAT, STR

from .continuous import CompanionForm, StateSpaceForm, num_den_params, ss_params


def sample_params(what: str = "the sample period") -> tuple[Param, Param]:
    return (
        Param("sample_time", FLOAT, "s", doc=what, gt=0),
        Param("offset", FLOAT, "s", default=0.0, doc="time of the first sample hit", ge=0),
    )


class UnitDelay(KernelMethods, Block):
    """Delays its input by one sample: y[k] = u[k-1], y[0] = x0.

    No direct feedthrough: it breaks any feedback loop it sits on (an algebraic loop of
    sampled blocks needs one). Scalar signals (or a batch of them).
    """

    type_name = "unit_delay"
    inputs = (Port("u", doc="input, sampled at the hits"),)
    outputs = (Port("y", doc="the input of the previous hit (x0 before the second hit)"),)
    params = sample_params() + (
        Param("x0", FLOAT, default=0.0, doc="output until the first sample has gone through (units of u)"),
    )
    n_states = 1
    direct_feedthrough = False
    linear = True

    def initial_state(self, p):
        return np.array([p.x0])

    def arithmetic(self, p, w):
        return Kernel(output=("y0 = x0",), update=("zn0 = u0",))

    def linearize(self, p):
        return np.zeros((1, 1)), np.ones((1, 1)), np.ones((1, 1)), np.zeros((1, 1))

    def icon(self, p):
        return Icon((frac("1", "z"), text(f"T = {num(p.sample_time)} s")))


class ZeroOrderHold(KernelMethods, Block):
    """Samples its input at the hits and holds it in between: y(t) = u(t_k) for t_k <= t < t_k+1.

    Between the start and the first hit (at `offset`) it holds the input's initial value.
    Direct feedthrough: the sample is the input at the hit itself.
    """

    type_name = "zero_order_hold"
    inputs = (Port("u", doc="the signal to sample"),)
    outputs = (Port("y", doc="the last sample, held"),)
    params = sample_params()
    direct_feedthrough = True
    linear = True

    def arithmetic(self, p, w):
        return Kernel(output=("y0 = u0",))  # at the hits; held in between by the engine

    def linearize(self, p):
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.ones((1, 1))

    def icon(self, p):
        return Icon((text(f"T = {num(p.sample_time)} s"),))


class DiscreteTransferFunction(CompanionForm):
    """A discrete transfer function num(z)/den(z), coefficients in descending powers of z.

    It must be proper (causal: deg num <= deg den). Equal degrees (biproper): direct
    feedthrough, y[k] depends on u[k]; strictly proper: y[k] depends on past inputs only.
    num [1], den [1, -0.5] is y[k] = 0.5 y[k-1] + u[k-1]. Starts at rest (zero state).
    """

    type_name = "discrete_transfer_function"
    inputs = (Port("u", doc="input, sampled at the hits"),)
    outputs = (Port("y", doc="output, held between hits"),)
    params = num_den_params("z") + sample_params()
    variable = "z"

    def icon(self, p):
        return Icon((frac(poly(p.num, "z"), poly(p.den, "z")), text(f"T = {num(p.sample_time)} s")))


class DiscreteStateSpace(StateSpaceForm):
    """A discrete state-space system x[k+1] = a x[k] + b u[k], y[k] = c x[k] + d u[k], from x0.

    Sizes and signal shapes as for state_space: a n x n, b n x m, c q x n, d q x m (a single
    0: all zeros); u is a scalar for m = 1, a vector of m values otherwise; y a scalar for
    q = 1, a vector of q values otherwise. Direct feedthrough when d has a non-zero entry.
    """

    type_name = "discrete_state_space"
    params = ss_params() + sample_params()


INTEGRATION_METHODS = ("forward_euler", "backward_euler", "trapezoidal")


class DiscreteIntegrator(KernelMethods, Block):
    """A sampled integrator y[k] ~ gain * integral of u, by forward Euler, backward Euler or the trapezoidal rule.

    At period T, with the accumulated state x (x[0] = x0):
    - forward_euler:  y[k] = x[k];                       x[k+1] = x[k] + gain T u[k]  (no feedthrough)
    - backward_euler: y[k] = x[k] + gain T u[k];         x[k+1] = y[k]
    - trapezoidal:    y[k] = x[k] + gain T/2 (u[k] + u[k-1]), x[k+1] = y[k]  (u[-1] = 0; Tustin)
    the z-domain forms gain T/(z - 1), gain T z/(z - 1) and gain T/2 (z + 1)/(z - 1). With
    `lower`/`upper` the output is clipped and the state kept inside the limits (no windup).
    """

    type_name = "discrete_integrator"
    inputs = (Port("u", doc="the integrand, sampled at the hits"),)
    outputs = (Port("y", doc="the integral (gain times units of u times seconds), held between hits"),)
    params = sample_params() + (
        Param("method", STR, default="forward_euler", choices=INTEGRATION_METHODS, doc="the integration rule"),
        Param("gain", FLOAT, default=1.0, doc="factor of the integral"),
        Param("x0", FLOAT, default=0.0, doc="initial value of the integral"),
        Param("lower", OPT_FLOAT, default=None, doc="lowest value of the integral; none: unlimited"),
        Param("upper", OPT_FLOAT, default=None, doc="highest value of the integral; none: unlimited"),
    )
    linear = True  # without limits; linearize ignores them

    def validate(self, p):
        lo = -np.inf if p.lower is None else p.lower
        hi = np.inf if p.upper is None else p.upper
        if lo >= hi:
            yield "lower", f"lower ({lo:g}) is not below upper ({hi:g})", "make lower < upper"
        elif not lo <= p.x0 <= hi:
            yield "x0", f"x0 = {p.x0:g} lies outside [{lo:g}, {hi:g}]", "start the integral inside its limits"

    def prepare(self, p):
        p.lo = -np.inf if p.lower is None else p.lower
        p.hi = np.inf if p.upper is None else p.upper
        p.kT = p.gain * p.sample_time
        return p

    def n_states(self, p):
        return 2 if p.method == "trapezoidal" else 1  # [x, u[k-1]]

    def direct_feedthrough(self, p):
        return p.method != "forward_euler"

    def initial_state(self, p):
        x = np.zeros(self.n_states(p))
        x[0] = p.x0
        return x

    def arithmetic(self, p, w):
        """The output clipped to the limits (when given), and the next state: y (forward Euler: the
        clipped x0 + kT u; trapezoidal: and u[k])."""
        limited = p.lower is not None or p.upper is not None
        lo, hi = (w.lit(p.lo), w.lit(p.hi)) if limited else ("", "")

        def clipped(v: str) -> str:
            return f"{lo} if {v} < {lo} else {hi} if {v} > {hi} else {v}" if limited else v
        if p.method == "forward_euler":
            return Kernel(output=(f"y0 = {clipped('x0')}",),
                          update=(f"w0 = x0 + {w.lit(p.kT)} * u0", f"zn0 = {clipped('w0')}"))
        v = f"x0 + {w.lit(p.kT)} * u0" if p.method == "backward_euler" else f"x0 + {w.lit(0.5 * p.kT)} * (u0 + x1)"
        update = ("zn0 = y0", "zn1 = u0") if p.method == "trapezoidal" else ("zn0 = y0",)
        return Kernel(output=(f"w0 = {v}", f"y0 = {clipped('w0')}"), update=update)

    def linearize(self, p):
        kT = p.kT
        if p.method == "forward_euler":
            return np.ones((1, 1)), np.array([[kT]]), np.ones((1, 1)), np.zeros((1, 1))
        if p.method == "backward_euler":
            return np.ones((1, 1)), np.array([[kT]]), np.ones((1, 1)), np.array([[kT]])
        # x' = x + kT/2 (u + up), up' = u; y = x + kT/2 (u + up)
        A = np.array([[1.0, 0.5 * kT], [0.0, 0.0]])
        B = np.array([[0.5 * kT], [1.0]])
        C = np.array([[1.0, 0.5 * kT]])
        D = np.array([[0.5 * kT]])
        return A, B, C, D
