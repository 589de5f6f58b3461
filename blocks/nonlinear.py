"""Nonlinear blocks: saturation, dead zone, rate limiter, quantizer, lookup table, relay, backlash, friction."""

from __future__ import annotations

import numpy as np

from gflow.block import MAJOR, Block, Icon, Limits, Param, Port
from gflow.codegen.form import interp_text
from gflow.kernel import Kernel, KernelMethods
from gflow.notation import limits, num, text
from gflow.params import BOOL, FLOAT, LIMIT, STR, VECTOR


# Static blocks are pure functions of u. The rate limiter, relay and backlash remember a
# value: they are MAJOR blocks, whose state the engine replaces once per accepted solver
# step (`update`), while `output` runs at every stage from that state and the current input,
# so rejected or intermediate stages change nothing.

# A rate of inf ("no limit") times a time step of 0 would be NaN: inf rates are capped to a
# finite rate no signal reaches, whose product with any step is still finite or +-inf.
RATE_CAP = 1e300


def clip_kernel(y: str, v: str, lo, hi, w) -> str:
    """The kernel statement y = clip(v, lo, hi) (NaN passes through), its limits written by w."""
    lo, hi = w.lit(lo), w.lit(hi)
    return f"{y} = {lo} if {v} < {lo} else {hi} if {v} > {hi} else {v}"


def _order_check(p, low: str, high: str):
    lo, hi = getattr(p, low), getattr(p, high)
    if np.any(np.asarray(lo) > np.asarray(hi)):
        yield low, f"{low} ({lo:g}) is above {high} ({hi:g})", f"make {low} <= {high} (swap them?)"


class Saturation(KernelMethods, Block):
    """Clips its input to [lower, upper]: y = min(max(u, lower), upper)."""

    type_name = "saturation"
    inputs = (Port("u", doc="the signal to clip"),)
    outputs = (Port("y", doc="the clipped signal, in [lower, upper]"),)
    params = (
        Param("lower", LIMIT, doc="lowest output (in the signal's units; -inf: no lower limit)"),
        Param("upper", LIMIT, doc="highest output (in the signal's units; inf: no upper limit)"),
    )

    def validate(self, p):
        yield from _order_check(p, "lower", "upper")

    def arithmetic(self, p, w):
        return Kernel(output=(clip_kernel("y0", "u0", p.lower, p.upper, w),))

    def icon(self, p):
        return Icon((text(limits(p.lower, p.upper)),))

    def output_limits(self, p):
        return Limits(p.lower, p.upper)


class DeadZone(KernelMethods, Block):
    """Zero inside [lower, upper]; outside it the input minus the nearer edge: u - upper above, u - lower below."""

    type_name = "dead_zone"
    inputs = (Port("u", doc="the signal to pass through the dead zone"),)
    outputs = (Port("y", doc="0 inside [lower, upper], outside it u minus the nearer edge"),)
    params = (
        Param("lower", FLOAT, doc="start of the dead zone (in the signal's units)"),
        Param("upper", FLOAT, doc="end of the dead zone (in the signal's units)"),
    )

    def validate(self, p):
        yield from _order_check(p, "lower", "upper")

    def arithmetic(self, p, w):
        return Kernel(output=(clip_kernel("w0", "u0", p.lower, p.upper, w), "y0 = u0 - w0"))

    def icon(self, p):
        return Icon((text(f"[{num(p.lower)}, {num(p.upper)}]"),))



class RateLimiter(Block):
    """Limits how fast the output may change: it rises at most `rising` and falls at most |falling| per second.

    Between solver steps the output is y = y_prev + clip(u - y_prev, falling (t - t_prev),
    rising (t - t_prev)), where (y_prev, t_prev) is the output at the last accepted step:
    a step input becomes a ramp of exactly the limiting slope, whatever the solver's steps.
    `falling` is negative (as in Simulink): falling: -2 lets the output drop 2 units per
    second. inf / -inf mean no limit in that direction. The first output equals the input.
    """

    type_name = "rate_limiter"
    inputs = (Port("u", doc="the signal to follow"),)
    outputs = (Port("y", doc="the rate-limited signal, in the units of u"),)
    params = (
        Param("rising", LIMIT, "u/s", gt=0, doc="largest rate of increase, signal units per second"),
        Param("falling", LIMIT, "u/s", lt=0, doc="largest rate of decrease, signal units per second, given as a negative number"),
    )
    n_states = 2  # [y_prev, t_prev]
    sample_time = MAJOR

    def prepare(self, p):
        p.up = np.minimum(p.rising, RATE_CAP)
        p.down = np.maximum(p.falling, -RATE_CAP)
        return p

    def initial_state(self, p):
        # t_prev = -inf makes the allowed change unbounded: the first output is the input
        return np.array([0.0, -np.inf])

    def output(self, t, x, u, p):
        y_prev = x[0]
        dt = t - x[1]
        return y_prev + np.minimum(np.maximum(u[0] - y_prev, p.down * dt), p.up * dt)

    def update(self, t, x, u, p):
        z = np.empty_like(x)
        z[0] = self.output(t, x, u, p)
        z[1] = t
        return z


def _round_half_away(v):
    """Round to the nearest integer, halves away from zero (as MATLAB's round)."""
    r = np.trunc(v)
    frac = v - r  # exact in floating point
    return r + (np.abs(frac) >= 0.5) * np.sign(v)


class Quantizer(Block):
    """Rounds its input to the nearest multiple of `interval`: y = interval round(u / interval), halves away from zero."""

    type_name = "quantizer"
    inputs = (Port("u", doc="the signal to quantize"),)
    outputs = (Port("y", doc="u rounded to the nearest multiple of interval"),)
    params = (Param("interval", FLOAT, gt=0, doc="quantization step (in the signal's units)"),)

    def switches(self, p):
        return True  # a staircase

    def output(self, t, x, u, p):
        return p.interval * _round_half_away(u[0] / p.interval)


def pchip_slopes(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Derivatives at the knots of the shape-preserving piecewise cubic Hermite interpolant.

    Fritsch & Carlson (SIAM J. Numer. Anal. 17, 1980) with the one-sided end conditions of
    Moler, Numerical Computing with MATLAB, 3.6: the same interpolant as scipy's
    PchipInterpolator and MATLAB's pchip, in plain numpy so no scipy import is needed.
    """
    h = np.diff(x)
    m = np.diff(y) / h
    if len(x) == 2:
        return np.array([m[0], m[0]])
    d = np.zeros_like(y, dtype=float)
    sm = np.sign(m)
    flat = (sm[1:] != sm[:-1]) | (m[1:] == 0) | (m[:-1] == 0)
    w1 = 2 * h[1:] + h[:-1]
    w2 = h[1:] + 2 * h[:-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        whmean = (w1 / m[:-1] + w2 / m[1:]) / (w1 + w2)
        d[1:-1] = np.where(flat, 0.0, 1.0 / whmean)

    def end(h0, h1, m0, m1):
        e = ((2 * h0 + h1) * m0 - h0 * m1) / (h0 + h1)
        if np.sign(e) != np.sign(m0):
            return 0.0
        if np.sign(m0) != np.sign(m1) and abs(e) > 3 * abs(m0):
            return 3 * m0
        return e

    d[0] = end(h[0], h[1], m[0], m[1])
    d[-1] = end(h[-1], h[-2], m[-1], m[-2])
    return d


NEAREST_POINTS = 32  # a nearest table up to this long is a kernel (a chain of comparisons)


def table_kernel(xs, ys, slope_lo, slope_hi, extrapolate: bool, w) -> Kernel:
    """y0 = the linear table lookup of u0 through (xs, ys), xs increasing: held at the end values,
    or (extrapolate) continued along slope_lo below xs[0] and slope_hi above xs[-1]."""
    look = interp_text("u0", xs, ys)
    if not extrapolate:
        return Kernel(output=(f"y0 = {look}",))
    lo, hi = w.lit(float(xs[0])), w.lit(float(xs[-1]))
    return Kernel(output=(f"w0 = {look}", f"w1 = u0 - {lo} if u0 < {lo} else 0.0",
                          f"w2 = u0 - {hi} if u0 > {hi} else 0.0",
                          f"y0 = w0 + {w.lit(slope_lo)} * w1 + {w.lit(slope_hi)} * w2"))


class Lookup1D(KernelMethods, Block):
    """A 1-D lookup table y(u) through the points (x, y): linear, pchip (smooth, shape-preserving) or nearest.

    Outside [x[0], x[-1]] the output is the end value (extrapolate: false, i.e. clip) or
    continues along the end tangent of the interpolant (extrapolate: true): the end
    segment's slope for linear, the end derivative for pchip; nearest always holds the end
    value. Ties of nearest (u exactly between two points) take the upper point.
    """

    type_name = "lookup_1d"
    inputs = (Port("u", doc="the value to look up, in the units of x"),)
    outputs = (Port("y", doc="the interpolated table value, in the units of y"),)
    params = (
        Param("x", VECTOR, min_len=2, doc="breakpoints (input values), strictly increasing, in the input's units"),
        Param("y", VECTOR, min_len=2, doc="table values at the breakpoints, in the output's units"),
        Param("method", STR, default="linear", choices=("linear", "pchip", "nearest"), doc="interpolation between the points"),
        Param("extrapolate", BOOL, default=False, doc="false: hold the end values outside the table; true: extend along the end tangent"),
    )

    def switches(self, p):
        return p.method == "nearest"

    def validate(self, p):
        if len(p.x) != len(p.y):
            yield "y", f"x has {len(p.x)} points but y has {len(p.y)}", "give one y value per x value"
        if not np.all(np.isfinite(p.x)):
            yield "x", "x holds NaN or Inf", "give finite breakpoints"
        else:
            bad = np.flatnonzero(np.diff(p.x) <= 0)
            if bad.size:
                i = int(bad[0]) + 1
                yield ("x", f"x must be strictly increasing: x[{i}] = {p.x[i]:g} is not above x[{i - 1}] = {p.x[i - 1]:g}",
                       "sort the table by x and remove repeated x values")
        if not np.all(np.isfinite(p.y)):
            yield "y", "y holds NaN or Inf", "give finite table values"

    def prepare(self, p):
        x, y = p.x, p.y
        p.x0, p.xn, p.n = float(x[0]), float(x[-1]), len(x)
        h, m = np.diff(x), np.diff(y) / np.diff(x)
        if p.method == "pchip":
            d = pchip_slopes(x, y)
            p.c1 = d[:-1]
            p.c2 = (3 * m - 2 * d[:-1] - d[1:]) / h
            p.c3 = (d[:-1] + d[1:] - 2 * m) / (h * h)
            p.d_lo, p.d_hi = float(d[0]), float(d[-1])
        elif p.method == "nearest":
            p.mids = 0.5 * (x[:-1] + x[1:])
            p.d_lo = p.d_hi = 0.0
        else:
            p.d_lo, p.d_hi = float(m[0]), float(m[-1])
        p.extend = p.extrapolate and p.method != "nearest"
        return p

    def arithmetic(self, p, w):
        """The linear table (np.interp, extended along the end segments' slopes), or nearest (up to
        NEAREST_POINTS points: a chain of comparisons with the midpoints, a tie and NaN taking the
        upper value as searchsorted does); pchip keeps its method."""
        if p.method == "linear":
            return table_kernel(p.x, p.y, p.d_lo, p.d_hi, p.extend, w)
        if p.method == "nearest" and p.n <= NEAREST_POINTS:
            expr = w.lit(float(p.y[-1]))
            for k in reversed(range(p.n - 1)):
                expr = f"{w.lit(float(p.y[k]))} if u0 < {w.lit(float(p.mids[k]))} else {expr}"
            return Kernel(output=(f"y0 = {expr}",))
        return None

    def output(self, t, x, u, p):
        v = u[0]
        if p.method == "linear" or (p.method == "nearest" and p.n <= NEAREST_POINTS):
            return super().output(t, x, u, p)  # the arithmetic's numpy rendering
        if p.method == "pchip":
            vc = np.minimum(np.maximum(v, p.x0), p.xn)
            i = np.minimum(np.searchsorted(p.x, vc, side="right") - 1, p.n - 2)
            dx = vc - p.x[i]
            out = p.y[i] + dx * (p.c1[i] + dx * (p.c2[i] + dx * p.c3[i]))
        else:
            out = p.y[np.searchsorted(p.mids, v, side="right")]
        if p.extend:
            out = out + p.d_lo * np.minimum(v - p.x0, 0.0) + p.d_hi * np.maximum(v - p.xn, 0.0)
        return out


class Relay(Block):
    """On/off switching with hysteresis: on once u >= on_point, off once u <= off_point, unchanged in between.

    The output is on_value when on and off_value when off. The relay starts off, so an
    input between the two points at the start gives off_value. The on/off state is kept at
    accepted solver steps: an input that crosses both points within one step is missed, so
    limit max_step for fast inputs.
    """

    type_name = "relay"
    inputs = (Port("u", doc="the switching signal, in the units of on_point and off_point"),)
    outputs = (Port("y", doc="on_value when on, off_value when off"),)
    params = (
        Param("on_point", FLOAT, doc="input at or above which the relay switches on (in the input's units)"),
        Param("off_point", FLOAT, doc="input at or below which the relay switches off; <= on_point"),
        Param("on_value", FLOAT, default=1.0, doc="output when on"),
        Param("off_value", FLOAT, default=0.0, doc="output when off"),
    )
    n_states = 1  # 1.0 on, 0.0 off
    sample_time = MAJOR

    def switches(self, p):
        return True  # the output jumps where u crosses a point, inside a step

    def validate(self, p):
        if np.any(np.asarray(p.off_point) > np.asarray(p.on_point)):
            yield ("off_point", f"off_point ({p.off_point:g}) is above on_point ({p.on_point:g})",
                   "make off_point <= on_point: the band between them is the hysteresis")

    def _on(self, x, u, p):
        v = u[0]
        return (v >= p.on_point) | ((v > p.off_point) & (x[0] > 0.5))

    def output(self, t, x, u, p):
        return np.where(self._on(x, u, p), p.on_value, p.off_value)

    def update(self, t, x, u, p):
        z = np.empty_like(x)
        z[0] = np.where(self._on(x, u, p), 1.0, 0.0)
        return z


class Backlash(Block):
    """Play in a mechanical link: the output follows the input only after it has taken up a gap of `width`.

    While |u - y| < width/2 the output stays; beyond that it moves with the input, lagging
    by width/2 (Simulink's Backlash). The output is kept at accepted solver steps: a turn of
    the input inside one step is seen at the step's end, so limit max_step for fast inputs.
    """

    type_name = "backlash"
    inputs = (Port("u", doc="the driving side's position"),)
    outputs = (Port("y", doc="the driven side's position, always within width/2 of u"),)
    params = (
        Param("width", FLOAT, ge=0, doc="total play (dead band) in the input's units"),
        Param("initial", FLOAT, default=0.0, doc="output at the start"),
    )
    n_states = 1  # the output at the last accepted step
    sample_time = MAJOR

    def initial_state(self, p):
        return np.array([p.initial])

    def output(self, t, x, u, p):
        hw = 0.5 * p.width
        v = u[0]
        return np.minimum(np.maximum(x[0], v - hw), v + hw)

    def update(self, t, x, u, p):
        z = np.empty_like(x)
        z[0] = self.output(t, x, u, p)
        return z


class CoulombFriction(Block):
    """Coulomb and viscous friction: y = coulomb sign(u) + viscous u (a jump of 2 coulomb at u = 0).

    As Simulink's block of the same name, by default. A body that sticks (the other forces on
    it smaller than coulomb) then has its velocity sit at 0 while sign(u) flips between
    -1 and +1 from one solver stage to the next: a variable-step solver shrinks its steps to
    about 1e-7 s, and the run crawls until it stops stuck on the switch (E311, after 20,000
    tiny steps in a row: diagrams/stick_slip.yaml without its threshold stops so at t = 6.29 s,
    0.005 s after the mass stuck, having taken 2.4 rejected steps for each accepted one).
    `threshold` is the remedy Simscape's friction
    blocks use: below that speed the friction is linear, coulomb u / threshold, so the sticking
    is a smooth (if stiff) regime and the body creeps at about threshold (net force / coulomb).
    Choose it far below the speeds of interest, e.g. 1e-4 of them; rk45 then steps at about
    2.5 threshold / coulomb (the stiffness coulomb / threshold), rosenbrock23 at whatever the
    accuracy needs.
    """

    type_name = "coulomb_friction"
    inputs = (Port("u", doc="the relative velocity (any signal whose sign sets the friction's direction)"),)
    outputs = (Port("y", doc="the friction force, in the units of coulomb"),)
    params = (
        Param("coulomb", FLOAT, ge=0, doc="Coulomb (dry) friction level, in the output's units"),
        Param("viscous", FLOAT, default=0.0, doc="viscous friction coefficient: output units per input unit"),
        Param("threshold", FLOAT, default=0.0, ge=0, doc="speed (input units) below which the Coulomb part "
              "is linear, coulomb u / threshold; 0: the ideal jump (a sticking body makes solvers crawl)"),
    )

    def switches(self, p):
        return bool(np.any(p.coulomb != 0.0) and np.any(p.threshold == 0.0))  # the ideal jump at u = 0

    def output(self, t, x, u, p):
        v = u[0]
        if not np.any(p.threshold):  # the ideal jump (threshold may be one value per variant of a batch)
            return p.coulomb * np.sign(v) + p.viscous * v
        # linear below the threshold, sign(v) from it on (a variant with threshold 0: sign; NaN stays NaN)
        with np.errstate(divide="ignore", invalid="ignore"):
            return p.coulomb * np.where(np.abs(v) < p.threshold, v / p.threshold, np.sign(v)) + p.viscous * v
