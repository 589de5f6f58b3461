"""The solvers of SOLVERS and step-size control: order conditions of the tableaux, convergence slopes of every method, rejection and recovery."""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import pytest
import scipy.linalg

from gflow.solvers import (MAX_FACTOR, MIN_FACTOR, ROSENBROCK23, SAFETY, SOLVERS, ButcherTableau, RosenbrockMethod,
                           error_norm, hermite, rk_step, step_factor)

ALL = list(SOLVERS.values())
ADAPTIVE = [t for t in ALL if t.adaptive]
TABLEAUX = [t for t in ALL if isinstance(t, ButcherTableau)]  # the explicit Runge-Kutta methods
ADAPTIVE_TABLEAUX = [t for t in TABLEAUX if t.adaptive]


# --- order conditions, from the rooted trees (Butcher; Hairer I, II.2) ---------------------

@lru_cache(maxsize=None)
def trees(order: int) -> tuple:
    """Every rooted tree with `order` nodes, as a sorted tuple of its subtrees."""
    if order == 1:
        return ((),)
    out = set()
    for children in _forests(order - 1, order - 1):
        out.add(tuple(sorted(children)))
    return tuple(sorted(out))


def _forests(n: int, largest: int):
    """Multisets of trees with n nodes in all, each tree of at most `largest` nodes."""
    if n == 0:
        yield ()
        return
    for size in range(min(n, largest), 0, -1):
        for t in trees(size):
            for rest in _forests(n - size, size):
                if rest and _size(rest[0]) == size and rest[0] > t:
                    continue  # keep each multiset once: equal-sized trees in order
                yield (t,) + rest


def _size(t) -> int:
    return 1 + sum(_size(c) for c in t)


def _density(t) -> int:
    return _size(t) * math.prod(_density(c) for c in t)


def _stage_weights(t, A: np.ndarray) -> np.ndarray:
    """g(t): g(leaf) = 1; g([t1..tm]) = prod_k A g(t_k); the condition is b . g(t) = 1/density(t)."""
    g = np.ones(A.shape[0])
    for c in t:
        g = g * (A @ _stage_weights(c, A))
    return g


def order_defect(A: np.ndarray, b, order: int) -> float:
    """Largest violation of the order conditions of exactly this order."""
    b = np.asarray(b, dtype=float)
    return max(abs(b @ _stage_weights(t, A) - 1.0 / _density(t)) for t in trees(order))


def test_tree_counts_are_right():
    assert [len(trees(n)) for n in range(1, 7)] == [1, 1, 2, 4, 9, 20]


@pytest.mark.parametrize("tab", TABLEAUX, ids=lambda t: t.name)
def test_order_conditions_hold_up_to_the_declared_order_and_not_beyond(tab):
    for q in range(1, tab.order + 1):
        assert order_defect(tab.A, tab.b, q) < 1e-14, f"order {q} condition fails"
    assert order_defect(tab.A, tab.b, tab.order + 1) > 1e-6, "the method is of higher order than declared"


@pytest.mark.parametrize("tab", ADAPTIVE_TABLEAUX, ids=lambda t: t.name)
def test_embedded_weights_have_the_declared_error_order(tab):
    for q in range(1, tab.err_order + 1):
        assert order_defect(tab.A, tab.b_err, q) < 1e-14
    assert order_defect(tab.A, tab.b_err, tab.err_order + 1) > 1e-6
    assert tab.err_order < tab.order  # the estimate is the difference of two orders


@pytest.mark.parametrize("tab", TABLEAUX, ids=lambda t: t.name)
def test_tableau_is_consistent(tab):
    assert np.allclose(np.triu(tab.A), 0.0)
    assert np.allclose(tab.A.sum(axis=1), tab.c)
    assert math.isclose(sum(tab.b), 1.0)
    if tab.fsal:
        assert np.allclose(tab.A[-1], tab.b) and tab.c[-1] == 1.0
    assert tab.doc and str(tab.order) in tab.doc.replace("3(2)", "3").replace("5(4)", "5")


def test_bad_tableaux_are_refused_on_construction():
    with pytest.raises(ValueError, match="strictly lower"):
        ButcherTableau("x", a=((0.5,), (1.0,)), b=(0.5, 0.5), c=(0.0, 1.0), order=2)
    with pytest.raises(ValueError, match="row sums"):
        ButcherTableau("x", a=((), (0.5,)), b=(0.5, 0.5), c=(0.0, 1.0), order=2)
    with pytest.raises(ValueError, match="sum to 1"):
        ButcherTableau("x", a=((), (1.0,)), b=(0.5, 0.6), c=(0.0, 1.0), order=2)
    with pytest.raises(ValueError, match="FSAL"):
        ButcherTableau("x", a=((), (1.0,)), b=(0.5, 0.5), c=(0.0, 1.0), order=2, fsal=True)
    with pytest.raises(ValueError, match="err_order"):
        ButcherTableau("x", a=((), (1.0,)), b=(0.5, 0.5), c=(0.0, 1.0), order=2, b_err=(1.0, 0.0))
    with pytest.raises(ValueError, match="d must lie"):
        RosenbrockMethod("x", d=0.5, e32=1.0)


# --- the Rosenbrock method: its stability function, from one step on y' = lambda y ----------

def rosenbrock_growth(z: complex | float) -> complex:
    """R(z) = y1/y0 of one rosenbrock23 step of size 1 on y' = z y (a linear f: the Jacobian is exact).

    A complex z = a + bi is the real system [[a, -b], [b, a]]; one step maps it by a matrix
    whose eigenvalues are R(z) and its conjugate."""
    z = complex(z)
    A = np.array([[z.real, -z.imag], [z.imag, z.real]])

    def f(t, y):
        return A @ y
    method = ROSENBROCK23.with_tolerances(1.0, 1.0)  # the Jacobian's increments on the scale of the state, 1
    M = np.column_stack([rk_step(f, 0.0, e, 1.0, method, f(0.0, e))[0] for e in np.eye(2)])
    ev = np.linalg.eigvals(M)
    return complex(ev[np.argmax(ev.imag)] if z.imag > 0 else ev[0])


def test_rosenbrock_stability_function_is_the_papers():
    """R(z) = 1 + z w (2 - w + z w / 2), w = 1/(1 - d z): Shampine & Reichelt's formula on y' = z y, worked by hand."""
    d = 1.0 / (2.0 + math.sqrt(2.0))
    assert math.isclose(ROSENBROCK23.d, d) and math.isclose(ROSENBROCK23.e32, 6.0 + math.sqrt(2.0))
    for z in (-0.3, -2.0, -50.0, -1.0 + 3.0j):
        w = 1.0 / (1.0 - d * z)
        assert abs(rosenbrock_growth(z) - (1 + z * w * (2 - w + z * w / 2))) < 1e-7 * abs(z)


def test_rosenbrock_is_l_stable_and_second_order_at_zero():
    # L-stable: |R| <= 1 on the left half-plane, R -> 0 at infinity (a stiff mode is damped in one step)
    for z in (-1e-3, -1.0, -10.0, -1e4, 1e3j, -1e2 + 1e2j, -1e-2 + 50j):
        assert abs(rosenbrock_growth(z)) <= 1.0 + 1e-12, z
    assert abs(rosenbrock_growth(-1e8)) < 1e-7
    # order 2 (not 3): R(z) - e^z ~ C z^3 with C != 0 for small z
    c = [(rosenbrock_growth(z) - np.exp(z)) / z ** 3 for z in (1e-2, 5e-3)]
    assert abs(c[0] - c[1]) < 0.01 * abs(c[0]) and abs(c[0]) > 1e-3


# --- convergence on a smooth linear ODE with a known solution ------------------------------

A_OSC = np.array([[0.0, 1.0], [-4.0, -0.4]])  # a damped oscillator, x(t) = expm(A t) x0
X0 = np.array([1.0, 0.0])
T_END = 2.0


def oscillator(t, x):
    return A_OSC @ x


def step_from_x0(tab, h: float):
    """(x1, stages) of one step of size h from X0 at t = 0 on the oscillator."""
    return rk_step(oscillator, 0.0, X0, h, tab, oscillator(0.0, X0))


def log_slope(h, err) -> float:
    """The slope of log(err) over log(h): the order with which err shrinks with h."""
    return np.polyfit(np.log(h), np.log(err), 1)[0]


def integrate_fixed(tab, n: int) -> np.ndarray:
    h = T_END / n
    x = X0.copy()
    for k in range(n):
        x, _ = rk_step(oscillator, k * h, x, h, tab, oscillator(k * h, x))
    return x


@pytest.mark.parametrize("tab", ALL, ids=lambda t: t.name)
def test_convergence_slope_matches_the_order(tab):
    exact = scipy.linalg.expm(A_OSC * T_END) @ X0
    # step counts chosen so the errors stay well above round-off and in the asymptotic range
    ns = np.array([40, 80, 160, 320]) if tab.order < 5 else np.array([10, 20, 40, 80])
    errs = np.array([np.max(np.abs(integrate_fixed(tab, n) - exact)) for n in ns])
    assert np.all(errs > 1e-13)
    slope = log_slope(T_END / ns, errs)
    assert abs(slope - tab.order) <= 0.3, f"{tab.name}: slope {slope:.2f}, order {tab.order}"


@pytest.mark.parametrize("tab", ADAPTIVE, ids=lambda t: t.name)
def test_local_error_estimate_scales_with_the_embedded_order(tab):
    """err ~ h^(err_order+1) for the local estimate (units of atol with rtol = 0)."""
    hs = np.array([0.04, 0.02, 0.01])
    est = []
    for h in hs:
        x1, ks = step_from_x0(tab, h)
        est.append(error_norm(tab, ks, h, X0, x1, 0.0, 1.0))
    slope = log_slope(hs, est)
    assert abs(slope - (tab.err_order + 1)) <= 0.3


def test_rk_step_leaves_the_callers_first_stage_alone():
    """A rejected step must not change k1 (the FSAL aliasing bug)."""
    k1 = oscillator(0.0, X0)
    before = k1.copy()
    for tab in ALL:
        _, ks = rk_step(oscillator, 0.0, X0, 0.1, tab, k1)
        assert np.array_equal(k1, before)
        assert ks[0] is k1


def test_fsal_last_stage_is_the_derivative_at_the_new_state():
    for tab in ADAPTIVE:
        x1, ks = step_from_x0(tab, 0.1)
        np.testing.assert_allclose(ks[-1], oscillator(0.1, x1), rtol=1e-14)


def test_no_stage_is_evaluated_after_t_cap():
    seen = []

    def f(t, x):
        seen.append(t)
        return -x
    for tab in ALL:
        seen.clear()
        t_cap = math.nextafter(1.0, 0.0)
        rk_step(f, 0.5, np.ones(1), 0.5, tab, f(0.5, np.ones(1)), t_cap)
        assert max(seen) <= t_cap < 1.0


# --- step-size control ---------------------------------------------------------------------

def test_step_factor_is_limited_and_has_the_right_exponent():
    assert step_factor(0.0, 4) == MAX_FACTOR
    assert step_factor(1e12, 4) == MIN_FACTOR
    assert step_factor(1e-12, 4) == MAX_FACTOR
    assert math.isclose(step_factor(1.0, 4), SAFETY)
    assert math.isclose(step_factor(2.0, 4), SAFETY * 2.0 ** (-1 / 5))


def test_error_norm_is_rms_in_units_of_the_tolerance():
    tab = SOLVERS["rk23"]
    x = np.array([1.0, -2.0])
    ks = [np.array([1.0, 1.0])] * tab.stages
    # sum(E) = 0, so equal stages give a zero estimate; a stage difference gives h*E_j*dk
    assert error_norm(tab, ks, 0.1, x, x, 1e-3, 1e-6) < 1e-12  # round-off of sum(E) = 0
    ks = [np.zeros(2)] * (tab.stages - 1) + [np.array([1.0, 1.0])]
    e = 0.1 * tab.E[-1]
    scale = 1e-6 + 1e-3 * np.abs(x)
    assert math.isclose(error_norm(tab, ks, 0.1, x, x, 1e-3, 1e-6), float(np.sqrt(np.mean((e / scale) ** 2))))


def test_hermite_dense_output_is_exact_for_cubics():
    def p(t):
        return 2 * t ** 3 - t ** 2 + 3

    def dp(t):
        return 6 * t ** 2 - 2 * t
    for t in (0.3, 0.55, 0.9):
        assert math.isclose(hermite(0.2, p(0.2), dp(0.2), 1.0, p(1.0), dp(1.0), t), p(t), rel_tol=1e-14)



@pytest.mark.parametrize("tab", ADAPTIVE, ids=lambda t: t.name)
def test_dense_output_matches_the_step_end_and_has_the_local_order(tab):
    from gflow.solvers import dense_output

    hs = np.array([0.1, 0.05, 0.025])
    errs = []
    for h in hs:
        x1, ks = step_from_x0(tab, h)
        np.testing.assert_allclose(dense_output(tab, 0.0, X0, h, x1, ks, ks[-1], h), x1, rtol=1e-13, atol=1e-15)
        mid = dense_output(tab, 0.0, X0, h, x1, ks, ks[-1], 0.4 * h)
        errs.append(np.max(np.abs(mid - scipy.linalg.expm(A_OSC * 0.4 * h) @ X0)))
    slope = log_slope(hs, errs)
    # a continuous extension of order q has a local error O(h^(q+1)): 4 for rk23's, 5 for rk45's
    assert abs(slope - (tab.P.shape[1] + 1)) <= 0.3, slope


# --- the step-size controller and the fixed-step grid (what the simulation loop asks of them) ---

def controller(**kw):
    from gflow.solvers import StepController
    args = dict(rtol=1e-6, atol=1e-9, min_step=1e-6, max_step=0.1, tol=1e-12)
    args.update(kw)
    return StepController(SOLVERS["rk45"], **args)


def test_the_controller_accepts_at_tolerance_and_rejects_above_it_by_the_limited_factor():
    from gflow.solvers import ACCEPT, REJECT
    c = controller()
    c.h = 0.01
    assert c.judge(0.5, 0.01, False) == ACCEPT and math.isclose(c.h, 0.01 * SAFETY * 0.5 ** (-1 / 5))
    assert c.judge(1e-20, 0.01, False) == ACCEPT and math.isclose(c.h, 0.01 * MAX_FACTOR)
    assert c.judge(0.0, 0.05, False) == ACCEPT and c.h == 0.1  # 5 x 0.05, held at max_step
    assert c.judge(4.0, 0.01, False) == REJECT and math.isclose(c.h, 0.01 * SAFETY * 4.0 ** (-1 / 5))
    assert c.judge(1e30, 0.01, False) == REJECT and math.isclose(c.h, 0.01 * MIN_FACTOR)
    assert c.judge(math.nan, 0.01, False) == REJECT and math.isclose(c.h, 0.01 * MIN_FACTOR)  # left the domain
    assert c.judge(1e30, 2e-6, False) == REJECT and c.h == 1e-6  # never below min_step
    # a step shortened to land on an event does not shrink the step after it
    c.h = 0.05
    assert c.judge(0.5, 0.001, True) == ACCEPT and c.h == 0.05


def test_at_min_step_a_step_with_too_large_an_error_is_accepted_and_counted_as_forced():
    """LabVIEW's behaviour, on which the seed paper's runs rely: FORCED, and the run goes on at min_step."""
    from gflow.solvers import ACCEPT, FORCED
    c = controller()
    assert c.judge(3.0, 1e-6, False) == FORCED and c.h == 1e-6
    assert c.judge(3.0, 1e-6 * (1 + 1e-12), False) == FORCED  # min_step to rounding
    assert c.judge(math.nan, 1e-6, False) == ACCEPT  # NaN at min_step: not forced (the state's check stops the run)


def test_the_controller_lands_on_events_and_splits_a_step_that_would_leave_a_sliver():
    c = controller(min_step=1e-6, max_step=0.1, tol=1e-12)
    c.h = 0.01
    assert c.propose(0.0, 1.0) == (0.01, False)
    assert c.propose(0.0, 0.01 + 1e-13) == (0.01 + 1e-13, True)   # within the tolerance: landed on
    assert c.propose(0.0, 0.004) == (0.004, True)                 # within reach: shortened to end there
    assert c.propose(0.0, 0.015) == (0.0075, False)               # two even steps, not 0.01 and 0.005
    c.h = 1.0
    assert c.propose(0.0, 10.0) == (0.1, False)                   # max_step


def test_the_first_step_is_given_or_estimated_as_scipy_does():
    import inspect

    from scipy.integrate._ivp.common import select_initial_step
    c = controller(max_step=1e6)
    assert c.start(None, 0.0, np.ones(2), np.ones(2), first=0.02) == 0 and c.h == 0.02
    assert c.start(None, 0.0, np.ones(2), np.ones(2), first=5e6) == 0 and c.h == 1e6
    f = lambda t, x: A_OSC @ x  # noqa: E731
    x0 = np.array([1.0, 0.5])
    assert c.start(f, 0.0, x0, f(0.0, x0)) == 1  # one more evaluation of f
    given = dict(fun=f, t0=0.0, y0=x0, t_bound=1e6, max_step=np.inf, f0=f(0.0, x0), direction=1.0,
                 order=SOLVERS["rk45"].err_order, rtol=1e-6, atol=1e-9)
    want = select_initial_step(**{k: v for k, v in given.items() if k in inspect.signature(select_initial_step).parameters})
    assert math.isclose(c.h, want, rel_tol=1e-12)


def test_the_fixed_step_grid_is_computed_from_its_index_and_kept_across_events():
    from gflow.solvers import ACCEPT, FixedStep
    g = FixedStep(0.0, 0.1, tol=1e-12)
    t = 0.0
    for _ in range(10):
        h, clamped = g.propose(t, math.inf)
        assert not clamped and g.judge(None, h, clamped) == ACCEPT
        t += h
    assert t == 1.0 and sum([0.1] * 10) != 1.0  # on the grid, not accumulated
    h, clamped = g.propose(1.0, 1.05)             # an event before the next grid point ends the step there
    assert (h, clamped) == (1.05 - 1.0, True) and not g.on_grid
    g.judge(None, h, clamped)
    assert g.propose(1.05, math.inf) == (g.t0 + 11 * 0.1 - 1.05, False)  # and the grid goes on
    g.judge(None, *g.propose(1.05, math.inf))
    h, clamped = g.propose(1.1, 1.2 + 1e-13)      # an event on the grid point: both, one step end
    assert clamped and g.on_grid and h == g.t0 + 12 * 0.1 - 1.1


def test_a_dense_step_evaluates_the_end_slope_once_and_never_past_t_cap():
    """A method without its own interpolant (and not FSAL) interpolates by cubic Hermite, with
    f at the step's end evaluated once, at t_cap when the step ended on a breakpoint."""
    from gflow.solvers import DenseStep
    heun_euler = ButcherTableau("heun_euler", a=((), (1.0,)), b=(0.5, 0.5), c=(0.0, 1.0), order=2,
                                b_err=(1.0, 0.0), err_order=1)
    seen = []

    def f(t, x):
        seen.append(t)
        return -x
    x0 = np.array([1.0])
    x1, K = rk_step(f, 0.0, x0, 0.1, heun_euler, f(0.0, x0))
    seen.clear()
    step = DenseStep(heun_euler, f).of(0.0, x0, 0.1, 0.1, x1, K, math.nextafter(0.1, 0.0))
    mid = [step.at(0.05), step.at(0.07)]
    assert len(seen) == 1 and seen[0] < 0.1
    assert mid[0] == hermite(0.0, x0, K[0], 0.1, x1, -x1, 0.05)
    assert step.at(0.1) == pytest.approx(x1, abs=1e-15)
    step.of(0.0, x0, 0.1, 0.1, x1, K, math.inf)
    step.at(0.05)
    assert seen[-1] == 0.1 and len(seen) == 2  # a new step: its own end slope
