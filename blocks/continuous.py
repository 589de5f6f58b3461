"""Continuous linear blocks: integrator, derivative, transfer function, state space, zpk, transport delay."""

from __future__ import annotations

import numpy as np

from gflow.block import MAJOR, Block, Icon, Limits, Param, Port
from gflow.kernel import Kernel, KernelMethods, LinearKernel

from gflow.notation import factors, frac, limits, num, poly, text
from gflow.params import COMPLEX_VECTOR, FLOAT, INT, MATRIX, OPT_FLOAT, OPT_VECTOR, STR, VECTOR


# --- polynomial and state-space helpers, shared with blocks.discrete and blocks.control ------

def strip_leading_zeros(c: np.ndarray) -> np.ndarray:
    nz = np.flatnonzero(c)
    return c[nz[0]:] if nz.size else np.zeros(1)


def companion(num: np.ndarray, den: np.ndarray):
    """Controllable canonical form of num/den (descending powers): (a_rev, c, d, n).

    States x1..xn with x1' = x2, ..., xn' = u - a_rev @ x; y = c @ x + d u.
    """
    den = strip_leading_zeros(np.asarray(den, dtype=float))
    num = strip_leading_zeros(np.asarray(num, dtype=float))
    lead = den[0]
    den = den / lead
    num = num / lead
    n = len(den) - 1
    b = np.concatenate([np.zeros(n + 1 - len(num)), num])
    d = b[0]
    a = den[1:]
    c = (b[1:] - a * d)[::-1].copy()
    return a[::-1].copy(), c, float(d), n


def coef_dot(c: np.ndarray, x):
    """c @ x over the states; coefficients stacked per variant of a batch, c (k, B), go column by column."""
    return c.dot(x) if c.ndim == 1 else np.sum(c * x, axis=0)  # ndarray.dot: a third of @'s call cost


def companion_matrices(a_rev: np.ndarray, c: np.ndarray, d: float, n: int):
    """(A, B, C, D) as 2-D arrays of the canonical form built by `companion`."""
    A = np.zeros((n, n))
    if n:
        A[:-1, 1:] = np.eye(n - 1)
        A[-1, :] = -a_rev
    B = np.zeros((n, 1))
    if n:
        B[-1, 0] = 1.0
    return A, B, np.asarray(c, dtype=float).reshape(1, n), np.array([[d]])


def polynomial_problems(num: np.ndarray, den: np.ndarray, var: str):
    """(param, what, fix) for a denominator that is zero or of lower degree than the numerator."""
    den_s = strip_leading_zeros(den)
    num_s = strip_leading_zeros(num)
    if not np.any(den):
        yield "den", "the denominator is zero", "give at least one non-zero coefficient"
    elif len(num_s) > len(den_s):
        yield ("den", f"improper: the numerator has degree {len(num_s) - 1}, the denominator {len(den_s) - 1}",
               f"a simulated transfer function needs deg(num) <= deg(den) in {var}; add poles (e.g. a fast "
               "filter 1/(s/N + 1)) or use a derivative block" if var == "s" else
               f"a causal discrete transfer function needs deg(num) <= deg(den) in {var}; multiply the "
               "denominator by z (one sample of delay) for each extra numerator degree")


def real_polynomial(roots: np.ndarray) -> np.ndarray:
    """Coefficients (descending) of prod (x - r) for roots closed under conjugation: real."""
    return np.real(np.poly(roots)) if len(roots) else np.ones(1)


def conjugate_problem(roots: np.ndarray) -> str:
    """'' when every complex root has its conjugate (same multiplicity), else which one lacks it."""
    left = [complex(r) for r in roots]
    while left:
        r = left.pop()
        tol = 1e-9 * max(1.0, abs(r))
        if abs(r.imag) <= tol:
            continue
        k = min(range(len(left)), key=lambda i: abs(left[i] - r.conjugate()), default=None)
        if k is None or abs(left[k] - r.conjugate()) > tol:
            return f"{r.real:g}{r.imag:+g}j has no conjugate {r.real:g}{-r.imag:+g}j"
        left.pop(k)
    return ""


def companion_step(x, u, p):
    """x1..xn-1 <- x2..xn, xn <- u - a_rev @ x: the derivative (continuous) or the next state (sampled)."""
    z = np.empty_like(x)
    z[:-1] = x[1:]
    z[-1] = u[0] - coef_dot(p.a_rev, x)
    return z


def num_den_params(var: str) -> tuple[Param, Param]:
    """The coefficient vectors of num(var)/den(var), descending powers of var (s or z)."""
    return (
        Param("num", VECTOR, doc=f"numerator coefficients, descending powers of {var}", min_len=1),
        Param("den", VECTOR, doc=f"denominator coefficients, descending powers of {var}", min_len=1),
    )


class CompanionForm(LinearKernel, Block):
    """A SISO transfer function realised in controllable canonical form (prepared p.a_rev, p.c, p.d, p.n).

    One realisation for the continuous and the sampled transfer functions: the same step is
    the derivative of a continuous block and the update of a sampled one (its timing decides
    which the engine calls). By default the polynomials are the parameters `num_den_params(variable)`;
    a block that builds them from other parameters (zpk, lead_lag) overrides validate and prepare.
    """

    linear = True
    variable = "s"  # of num and den: s continuous, z sampled (the fix validate proposes differs)

    def validate(self, p):
        yield from polynomial_problems(p.num, p.den, self.variable)

    def prepare(self, p):
        p.a_rev, p.c, p.d, p.n = companion(p.num, p.den)
        return p

    def n_states(self, p):
        return p.n

    def direct_feedthrough(self, p):
        return p.d != 0.0

    def output(self, t, x, u, p):
        # u is None exactly when d = 0 (no feedthrough); d may be one value per variant of a batch
        y = coef_dot(p.c, x) if p.n else 0.0
        return y if u is None else y + p.d * u[0]

    def derivative(self, t, x, u, p):
        return companion_step(x, u, p)

    def fusable(self, p):  # coefficients stacked per variant of a batch keep the methods
        return super().fusable(p) and np.ndim(p.a_rev) == 1 and np.ndim(p.c) == 1

    def update(self, t, x, u, p):
        return companion_step(x, u, p)

    def linearize(self, p):
        return companion_matrices(p.a_rev, p.c, p.d, p.n)


# --- the blocks ---------------------------------------------------------------------------

class Integrator(KernelMethods, Block):
    """Integrates its input: y = x0 + integral of u dt, optionally held inside [lower, upper].

    With limits the output is clipped and the state stops at the limit: while the state is
    at (or past) a limit and the input pushes further out, its derivative is zero, so it
    leaves the limit as soon as the input changes sign (no windup). The stop is a mode, as
    Simulink's limited integrator: decided after every accepted step and held over the next,
    and a variable-step solver ends the step in which the state reaches a limit there
    (located on the step's dense output), so the state stops at the limit (to about 1e-9 of
    a step's travel); a fixed-step solver stops it at the end of that step, up to a step's
    travel past the limit. The output never leaves [lower, upper].
    """

    type_name = "integrator"
    inputs = (Port("u", doc="the integrand"),)
    outputs = (Port("y", doc="the integral (clipped to the limits)"),)
    params = (
        Param("x0", FLOAT, default=0.0, doc="initial value of the integral (units of y)"),
        Param("lower", OPT_FLOAT, default=None, doc="lowest value of the integral; none: unlimited"),
        Param("upper", OPT_FLOAT, default=None, doc="highest value of the integral; none: unlimited"),
    )
    n_states = 1
    direct_feedthrough = False
    linear = True  # without limits; linearize ignores them

    def n_modes(self, p):
        return 1 if p.lower is not None or p.upper is not None else 0  # 1.0: stopped at a limit

    def validate(self, p):
        lo = -np.inf if p.lower is None else p.lower
        hi = np.inf if p.upper is None else p.upper
        if lo >= hi:
            yield "lower", f"lower ({lo:g}) is not below upper ({hi:g})", "make lower < upper"
        elif not lo <= p.x0 <= hi:
            yield "x0", f"x0 = {p.x0:g} lies outside [{lo:g}, {hi:g}]", "start the integral inside its limits"

    def prepare(self, p):
        p.limited = p.lower is not None or p.upper is not None
        p.lo = -np.inf if p.lower is None else p.lower
        p.hi = np.inf if p.upper is None else p.upper
        return p

    def initial_state(self, p):
        return np.array([p.x0])

    def arithmetic(self, p, w):
        if not p.limited:
            return Kernel(output=("y0 = x0",), derivative=("dx0 = u0",))
        lo, hi = w.lit(p.lo), w.lit(p.hi)
        # stopped (the mode, held over the step): the state at (or past) a limit and the input pushing on
        return Kernel(output=(f"y0 = {lo} if x0 < {lo} else {hi} if x0 > {hi} else x0",),
                      derivative=("dx0 = 0.0 if m0 else u0",),
                      modes=(f"nm0 = 1.0 if (x0 >= {hi} and u0 > 0) or (x0 <= {lo} and u0 < 0) else 0.0",))

    def linearize(self, p):
        return np.zeros((1, 1)), np.ones((1, 1)), np.ones((1, 1)), np.zeros((1, 1))

    def icon(self, p):
        lim = limits(p.lower, p.upper)
        return Icon((frac("1", "s"),) + ((text(lim),) if lim else ()))

    def output_limits(self, p):
        return Limits(p.lo, p.hi, "stopped at its limits") if p.limited else None


class Derivative(LinearKernel, Block):
    """A filtered derivative: y = n s / (s + n) u, the slope of u seen through a first-order filter.

    A pure derivative cannot be simulated (it is improper and amplifies noise without
    bound); below the bandwidth n (rad/s) the block differentiates, above it the gain levels
    off at n. Choose n a decade or more above the fastest dynamics that matter. The filter
    starts at rest (state 0), so a non-zero input at t = 0 gives an initial kick of n u(0)
    that decays with time constant 1/n. Biproper: the output depends on the current input.
    """

    type_name = "derivative"
    inputs = (Port("u", doc="the signal to differentiate"),)
    outputs = (Port("y", doc="its filtered rate of change (units of u per second)"),)
    params = (
        Param("n", FLOAT, "rad/s", doc="filter bandwidth: the block differentiates below it "
              "(e.g. 10 to 100 times the loop's crossover frequency)", gt=0),
    )
    n_states = 1
    direct_feedthrough = True
    linear = True

    def output(self, t, x, u, p):
        return p.n * (u[0] - x[0])

    def derivative(self, t, x, u, p):
        dx = np.empty_like(x)
        dx[0] = p.n * (u[0] - x[0])  # the state follows u through n/(s+n)
        return dx

    def linearize(self, p):
        n = p.n
        return np.array([[-n]]), np.array([[n]]), np.array([[-n]]), np.array([[n]])

    def icon(self, p):
        return Icon((frac(f"{num(p.n)} s", f"s + {num(p.n)}"),))


class TransferFunction(CompanionForm):
    """A continuous transfer function num(s)/den(s), coefficients in descending powers of s.

    It must be proper (deg num <= deg den). Strictly proper: no direct feedthrough, so it
    may close a feedback loop by itself; biproper: the output depends on the current input.
    Realised in controllable canonical form with zero initial state.
    """

    type_name = "transfer_function"
    inputs = (Port("u", doc="input signal"),)
    outputs = (Port("y", doc="output signal"),)
    params = num_den_params("s")

    def icon(self, p):
        return Icon((frac(poly(p.num), poly(p.den)),))


class ZPK(CompanionForm):
    """A transfer function from its zeros, poles and gain: gain * prod(s - zeros) / prod(s - poles).

    Locations are s-plane points in rad/s, numbers or text such as '-4.05+77.31j'; complex
    ones must come in conjugate pairs so that the system is real. Proper: at most as many
    zeros as poles (equal counts: direct feedthrough). Realised, like transfer_function, from
    the expanded real polynomials; `gain` multiplies the monic polynomials, it is not the DC gain.
    """

    type_name = "zpk"
    inputs = (Port("u", doc="input signal"),)
    outputs = (Port("y", doc="output signal"),)
    params = (
        Param("zeros", COMPLEX_VECTOR, "rad/s", default=[], doc="zeros: s-plane locations (none: [])"),
        Param("poles", COMPLEX_VECTOR, "rad/s", doc="poles: s-plane locations"),
        Param("gain", FLOAT, default=1.0, doc="factor of the monic polynomials (high-frequency gain "
              "when there are as many zeros as poles)"),
    )

    def validate(self, p):
        if len(p.zeros) > len(p.poles):
            yield ("zeros", f"improper: {len(p.zeros)} zeros but {len(p.poles)} poles",
                   "give at most as many zeros as poles (add a fast pole far left for each extra zero)")
        for name in ("zeros", "poles"):
            what = conjugate_problem(getattr(p, name))
            if what:
                yield name, f"complex {name} must come in conjugate pairs: {what}", "add the conjugate"

    def prepare(self, p):
        p.a_rev, p.c, p.d, p.n = companion(p.gain * real_polynomial(p.zeros), real_polynomial(p.poles))
        return p

    def icon(self, p):
        k = num(p.gain)
        top = (k + " " if k != "1" or not len(p.zeros) else "") + (factors(p.zeros) if len(p.zeros) else "")
        return Icon((frac(top, factors(p.poles)),))


def _matvec(M: np.ndarray, x):
    """M @ x; a matrix stacked per variant of a batch, M (rows, cols, B), goes column by column."""
    return np.einsum("ijb,jb->ib", M, x) if M.ndim == 3 else M @ x


def _times(M: np.ndarray, v, vector: bool):
    """M @ v for a vector signal; M[:, 0] times a scalar (or batch) signal otherwise."""
    if vector:
        return _matvec(M, v)
    return M[:, 0] * v if M.ndim == 3 else np.multiply.outer(M[:, 0], v)


def ss_problems(p):
    """(param, what, fix) for matrices a, b, c, d (and x0) whose sizes do not fit together."""
    a, b, c, d = p.a, p.b, p.c, p.d
    n = a.shape[0]
    if a.size == 0:
        yield "a", "a is empty: a state-space system needs at least one state", "for a static map use a gain block"
        return
    if a.shape[0] != a.shape[1]:
        yield "a", f"a must be square; it is {a.shape[0]}x{a.shape[1]}", "give n rows of n numbers"
        return
    if b.shape[0] != n:
        yield ("b", f"b has {b.shape[0]} rows but a is {n}x{n}",
               f"give b as {n} rows (one per state), one column per input, e.g. [[0], [1]]")
    if c.shape[1] != n:
        yield ("c", f"c has {c.shape[1]} columns but a is {n}x{n}",
               f"give c as one row of {n} numbers per output, e.g. [[1, 0]]")
    m, q = b.shape[1], c.shape[0]
    if d.shape != (1, 1) and d.shape != (q, m):
        yield ("d", f"d is {d.shape[0]}x{d.shape[1]} but the system has {q} output(s) and {m} input(s)",
               f"give d as {q}x{m} (or a single 0)")
    if p.x0 is not None and len(p.x0) != n:
        yield "x0", f"x0 has {len(p.x0)} values but the system has {n} states", f"give {n} values"


def ss_prepare(p):
    """Normalised matrices and port shapes of a state-space block (after ss_problems passed)."""
    n = p.a.shape[0]
    m, q = p.b.shape[1], p.c.shape[0]
    p.D = np.broadcast_to(p.d, (q, m)).astype(float) if p.d.shape == (1, 1) else p.d
    p.m, p.q, p.ns = m, q, n
    p.u_vector, p.y_vector = m > 1, q > 1
    p.has_d = bool(np.any(p.D))
    p.x_init = np.zeros(n) if p.x0 is None else np.asarray(p.x0, dtype=float)
    return p


def ss_fix_b(p):
    """A flat list [b1, ..., bn] for b means a column when a has n > 1 states and one input."""
    n = p.a.shape[0]
    if p.b.shape == (1, n) and n > 1:
        p.b = p.b.reshape(n, 1)
    return p


def _plus(a: np.ndarray, b) -> np.ndarray:
    """a + b where a may be a batch (k, B) and b one value per row (k,): an input the variants share."""
    return a + b[:, None] if a.ndim == 2 and np.ndim(b) == 1 else a + b


def ss_output(x, u, p):
    y = _matvec(p.c, x)
    if p.has_d:
        y = _plus(y, _times(p.D, u[0], p.u_vector))
    return y if p.y_vector else y[0]


def ss_next(x, u, p):
    """A x + B u: the derivative (continuous) or the next state (discrete)."""
    return _plus(_matvec(p.a, x), _times(p.b, u[0], p.u_vector))


def ss_params(a_unit: str = "") -> tuple[Param, ...]:
    """The matrices and initial state of a state-space block; a_unit: 1/s when continuous."""
    return (
        Param("a", MATRIX, a_unit, doc="state matrix, n x n (rows of numbers)"),
        Param("b", MATRIX, doc="input matrix, n x m (one column per input)"),
        Param("c", MATRIX, doc="output matrix, q x n (one row per output)"),
        Param("d", MATRIX, default=0.0, doc="feedthrough matrix, q x m; 0: none"),
        Param("x0", OPT_VECTOR, default=None, doc="initial state, n values; none: zeros"),
    )


class StateSpaceForm(LinearKernel, Block):
    """A state-space system from matrices a, b, c, d and x0 (`ss_params`), checked and prepared by the ss_ helpers.

    One realisation for the continuous and the sampled state-space blocks: a x + b u is the
    derivative of a continuous block and the update of a sampled one (its timing decides
    which the engine calls).
    """

    inputs = (Port("u", doc="input: a scalar, or a vector of m values when b has m > 1 columns"),)
    outputs = (Port("y", doc="output: a scalar, or a vector of q values when c has q > 1 rows"),)
    linear = True

    def validate(self, p):
        yield from ss_problems(ss_fix_b(p))

    def prepare(self, p):
        return ss_prepare(ss_fix_b(p))

    def n_states(self, p):
        return p.ns

    def direct_feedthrough(self, p):
        return p.has_d

    def initial_state(self, p):
        return p.x_init

    def output(self, t, x, u, p):
        return ss_output(x, u, p)

    def derivative(self, t, x, u, p):
        return ss_next(x, u, p)

    def update(self, t, x, u, p):
        return ss_next(x, u, p)

    def vector_valued(self, p):
        return p.y_vector

    def fusable(self, p):  # vector signals and matrices stacked per variant keep the methods
        return super().fusable(p) and not (p.u_vector or p.y_vector) and np.ndim(p.a) == 2


    def linearize(self, p):
        return p.a.copy(), p.b.copy(), p.c.copy(), p.D.copy()


class StateSpace(StateSpaceForm):
    """A continuous state-space system x' = a x + b u, y = c x + d u, starting at x0.

    Sizes: a is n x n, b n x m, c q x n, d q x m (a single 0 means all zeros). With one
    input (m = 1) the port u carries a scalar signal; with m > 1 it carries a vector of m
    values (from a block that outputs a vector, e.g. another state_space with q = m); likewise
    y is a scalar for q = 1 and a vector of q values otherwise. A flat list for b, [b1, ..., bn],
    is read as a column. Direct feedthrough when d has a non-zero entry.
    """

    type_name = "state_space"
    params = ss_params("1/s")

    def icon(self, p):
        return Icon((text("ẋ = Ax + Bu"), text("y = Cx + Du"), text(f"{np.shape(p.a)[0]} states")))


# --- transport delay --------------------------------------------------------------------------

# its state: [count, head, t_first, times (ring of n), values (ring of n)]
SAME_INSTANT = 1e-12  # relative: records closer than this are the two sides of one instant (a jump)
_COUNT, _HEAD, _FIRST, _RING = 0, 1, 2, 3


class TransportDelay(Block):
    """Delays its input by a fixed time: y(t) = u(t - delay), and `initial` until t - delay reaches the start.

    The input is recorded after every accepted solver step in a ring buffer of `buffer_size`
    points. Between them the output is, by default, the shape-preserving cubic (PCHIP) through
    them: smooth, so an adaptive solver does not see a kink at every recorded point (with
    `interpolation: linear`, as Simulink's block, the paper's PID loop delayed 3 ms takes three
    times as many rejected steps), accurate to O(h^3) on smooth inputs and without overshoot at
    a delayed jump; where the input itself has a kink its slope there is averaged over the two
    neighbouring steps (linear interpolation is exact across a kink between straight pieces).
    The output reads only the past, so the block has no direct feedthrough and a delay breaks
    an algebraic loop. Where the delay is shorter than a step, t - delay lies past the last
    recorded point and the output holds that point: choose max_step (or step) at most the
    delay for an exact delay. A jump of a source or of a sampled signal (at a sample hit: a
    digital controller's output) comes out as a jump, `delay` later (the engine records both
    sides of it and lands a step on its echo); a jump the solver does not know of (a switch
    inside a step, a comparison on a continuous signal) comes out spread over the step that
    crossed it. The buffer must hold delay / step points
    (with rk4 at 1e-4 s a 50 ms delay needs 500): when the history no longer reaches back to
    t - delay the run stops with an error saying how large to make it.
    Use it for dead time in a plant (a conveyor, a pipe) or for the latency of a link.
    """

    type_name = "transport_delay"
    inputs = (Port("u", doc="the signal to delay"),)
    outputs = (Port("y", doc="u(t - delay), in the units of u"),)
    params = (
        Param("delay", FLOAT, "s", gt=0, doc="the time delay"),
        Param("initial", FLOAT, default=0.0, doc="the output until t - delay reaches the start of the run"),
        Param("buffer_size", INT, default=1024, ge=2, le=1_000_000, doc="points of input history kept: at least delay / step"),
        Param("interpolation", STR, default="pchip", choices=("pchip", "linear"),
              doc="between recorded points: pchip (smooth, no overshoot) or linear (as Simulink's)"),
        Param("pade_order", INT, default=5, ge=1, le=10, doc="order of the rational approximation of e^(-delay s) "
              "that linear analysis (gflow analyze) uses; the simulation delays exactly"),
    )
    sample_time = MAJOR
    direct_feedthrough = False
    linear = True  # e^(-delay s): linearize gives its Pade approximant

    def linearize(self, p):
        # realised in the scaled variable sigma = delay s (coefficients of order 1, where those in s
        # span delay^-order: a companion form of those loses digits), then A, B scaled back by 1/delay
        A, B, C, D = companion_matrices(*companion(*pade(1.0, p.pade_order)))
        return A / p.delay, B / p.delay, C, D

    def linear_how(self, p):
        return f"Pade approximant of order {p.pade_order} of e^(-{p.delay:g} s)"

    def n_states(self, p):
        return _RING + 2 * p.buffer_size

    def time_delay(self, p):
        return p.delay

    def output(self, t, x, u, p):
        if x.ndim == 2:
            return _delayed_batch(t, x, p)
        n = p.buffer_size
        count = int(round(x[_COUNT]))
        tq = t - p.delay
        if count <= 0 or not tq >= x[_FIRST]:
            return p.initial
        oldest = (int(round(x[_HEAD])) - count) % n
        times, values = x[_RING:_RING + n], x[_RING + n:]
        if tq < times[oldest]:
            if count < n:  # a history that has not wrapped starts at t_first: not a state a run reaches
                return float("nan")
            t_old, t_new = times[oldest], times[(oldest + count - 1) % n]
            need = int(np.ceil(2.0 * p.delay / ((t_new - t_old) / max(count - 1, 1)))) if t_new > t_old else 2 * n
            raise ValueError(f"its history of {n} points (buffer_size) no longer reaches back to t - delay = {tq:g} s: "
                             f"it holds {t_old:g} s to {t_new:g} s; raise buffer_size (to about {need} at these "
                             "steps), or take larger steps")
        lo, hi = 0, count - 1  # in ring order from the oldest: times[lo] <= tq
        last = (oldest + hi) % n
        if tq >= times[last]:
            return float(values[last])
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if times[(oldest + mid) % n] <= tq:
                lo = mid
            else:
                hi = mid
        i, j = (oldest + lo) % n, (oldest + hi) % n
        h = times[j] - times[i]
        d = (values[j] - values[i]) / h
        if p.interpolation == "linear":
            return float(values[i] + (tq - times[i]) * d)
        # the slopes at both ends: shape-preserving (PCHIP) from the neighbouring secants, one-sided at the ends
        di = _pchip_slope(times, values, (oldest + lo - 1) % n, i, j, d) if lo > 0 else d
        dj = _pchip_slope(times, values, i, j, (oldest + hi + 1) % n, d, left=False) if hi < count - 1 else d
        s = (tq - times[i]) / h
        s2, s3 = s * s, s * s * s
        return float((2 * s3 - 3 * s2 + 1) * values[i] + (s3 - 2 * s2 + s) * h * di
                     + (-2 * s3 + 3 * s2) * values[j] + (s3 - s2) * h * dj)

    def update(self, t, x, u, p):
        # one variant (x of shape (k,)) or a batch ((k, B)): count and head per column, as its own
        z = x.copy()
        n = p.buffer_size
        count = np.rint(x[_COUNT]).astype(int)
        head = np.rint(x[_HEAD]).astype(int) % n
        prev = (head - 1) % n
        cols = np.arange(x.shape[1]) if x.ndim == 2 else ()
        last_t = x[_RING + prev, cols] if x.ndim == 2 else x[_RING + prev]
        same = (count > 0) & (last_t >= t)  # the same instant again (an event after a step): replace its point
        head = np.where(same, prev, head)
        count = np.where(same, count - 1, count)
        z[_FIRST] = np.where(count <= 0, t, x[_FIRST])
        if x.ndim == 2:
            z[_RING + head, cols] = t
            z[_RING + n + head, cols] = u[0]
        else:
            z[_RING + int(head)] = t
            z[_RING + n + int(head)] = u[0]
        z[_HEAD] = (head + 1) % n
        z[_COUNT] = np.minimum(np.maximum(count, 0) + 1, n)
        return z


def _pchip_slope(times, values, a: int, b: int, c: int, d_known: float, left: bool = True) -> float:
    """The Fritsch-Carlson slope at the middle point b of a, b, c (ring indices); d_known is the
    secant already computed (b -> c when left, a -> b otherwise). Zero at a local extremum, so a
    delayed step comes out without overshoot."""
    h1, h2 = times[b] - times[a], times[c] - times[b]
    tiny = SAME_INSTANT * max(1.0, abs(times[b]))
    if h1 <= tiny or h2 <= tiny:  # a jump's two sides (a breakpoint's left limit and value): one-sided
        return d_known
    d1 = (values[b] - values[a]) / h1 if left else d_known
    d2 = d_known if left else (values[c] - values[b]) / h2
    if d1 * d2 <= 0.0:
        return 0.0
    w1, w2 = 2 * h2 + h1, h2 + 2 * h1
    return (w1 + w2) / (w1 / d1 + w2 / d2)


def pade(delay: float, order: int) -> tuple[np.ndarray, np.ndarray]:
    """(num, den), descending powers of s, of the [order/order] Pade approximant of e^(-delay s)."""
    from math import factorial
    n = order
    c = [factorial(2 * n - k) * factorial(n) / (factorial(2 * n) * factorial(k) * factorial(n - k)) for k in range(n + 1)]
    num = np.array([c[k] * (-delay) ** k for k in range(n, -1, -1)])
    den = np.array([c[k] * delay ** k for k in range(n, -1, -1)])
    return num, den


def _delayed_batch(t: float, x: np.ndarray, p) -> np.ndarray:
    """TransportDelay.output for a batch, x of shape (k, B): every column's own ring searched at once
    (a bisection of fixed length over the columns), then the same interpolation as one variant's."""
    n = p.buffer_size
    B = x.shape[1]
    cols = np.arange(B)
    count = np.rint(x[_COUNT]).astype(int)
    head = np.rint(x[_HEAD]).astype(int) % n
    tq = t - np.broadcast_to(np.asarray(p.delay, dtype=float), (B,))
    times, values = x[_RING:_RING + n], x[_RING + n:]
    initial = np.broadcast_to(np.asarray(p.initial, dtype=float), (B,))
    before = (count <= 0) | ~(tq >= x[_FIRST])
    cnt = np.maximum(count, 1)
    oldest = (head - cnt) % n

    def at(arr, i):  # arr[(oldest + i) % n] per column
        return arr[(oldest + i) % n, cols]
    # a variant whose history no longer reaches back gets NaN: that variant fails, the others run on
    # (alone, the same variant stops with the error that says how large to make the buffer)
    lost = ~before & (tq < at(times, 0))
    last = cnt - 1
    after = tq >= at(times, last)
    lo, hi = np.zeros(B, dtype=int), np.maximum(last, 1)
    for _ in range(max(1, int(np.ceil(np.log2(n))) + 1)):
        mid = (lo + hi) // 2
        go = at(times, mid) <= tq
        lo, hi = np.where(go, mid, lo), np.where(go, hi, mid)
    hi = np.minimum(lo + 1, last)
    ti, tj, vi, vj = at(times, lo), at(times, hi), at(values, lo), at(values, hi)
    h = np.where(tj > ti, tj - ti, 1.0)
    d = (vj - vi) / h
    if p.interpolation == "linear":
        y = vi + (tq - ti) * d
    else:
        tiny = SAME_INSTANT * np.maximum(1.0, np.abs(ti))
        tp, vp = at(times, lo - 1), at(values, lo - 1)
        tn, vn = at(times, hi + 1), at(values, hi + 1)
        di = np.where(lo > 0, _pchip_slopes(ti - tp, h, (vi - vp) / np.where(ti > tp, ti - tp, 1.0), d, tiny,
                                            left=True), d)
        dj = np.where(hi < last, _pchip_slopes(h, tn - tj, d, (vn - vj) / np.where(tn > tj, tn - tj, 1.0), tiny,
                                               left=False), d)
        s = (tq - ti) / h
        s2, s3 = s * s, s * s * s
        y = (2 * s3 - 3 * s2 + 1) * vi + (s3 - 2 * s2 + s) * h * di + (-2 * s3 + 3 * s2) * vj + (s3 - s2) * h * dj
    y = np.where(after, at(values, last), y)
    return np.where(before, initial, np.where(lost, np.nan, y))


def _pchip_slopes(h1, h2, d1, d2, tiny, left: bool):
    """_pchip_slope over arrays: the Fritsch-Carlson slope from secants d1 (over h1) and d2 (over h2)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        w1, w2 = 2 * h2 + h1, h2 + 2 * h1
        fc = np.where(d1 * d2 > 0.0, (w1 + w2) / (w1 / d1 + w2 / d2), 0.0)
    one_sided = d2 if left else d1  # the secant of the segment itself
    return np.where((h1 <= tiny) | (h2 <= tiny), one_sided, fc)
