"""The stiff solver rosenbrock23 through the engine: stiff linear and chemical systems, the paper's PID loops, batches, dense output and failures."""

from __future__ import annotations

import functools
import math
import os
import textwrap

import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

import gflow
from gflow.batch import declared_values, prepare_variant, resolve_targets, run_alone, run_variants
from gflow.cli import main
from gflow.errors import SolverError
from gflow.solvers import ROSENBROCK23, SOLVERS, error_norm, rk_step, stepper

HERE = os.path.dirname(os.path.abspath(__file__))
DIAGRAMS = os.path.join(HERE, "..", "diagrams")


def model(tmp_path, text: str, **kw):
    p = tmp_path / "d.yaml"
    p.write_text(textwrap.dedent(text))
    return gflow.load(str(p), **kw)


def log_slope(h, err) -> float:
    return np.polyfit(np.log(h), np.log(err), 1)[0]


# --- the step on its own ------------------------------------------------------------------------

def prothero_robinson(lam: float):
    """x' = lam (x - sin t) + cos t, x(0) = 0: x = sin t for any lam, stiff for lam << -1, and f depends on t."""
    def f(t, x):
        return lam * (x - np.sin(t)) + np.cos(t)
    return f


@pytest.mark.parametrize("lam", [-10.0, -1e3, -1e5])
def test_order_two_on_a_stiff_time_dependent_problem(lam):
    """Slope 2 at fixed steps whatever the stiffness: the df/dt term is right (without it the stiff
    cases lose the order: their first-stage error is O(h) there)."""
    f = prothero_robinson(lam)
    method = ROSENBROCK23.with_tolerances(1.0, 1.0)
    ns = np.array([20, 40, 80, 160])
    errs = []
    for n in ns:
        h, x = 1.0 / n, np.zeros(1)
        for k in range(n):
            x, _ = rk_step(f, k * h, x, h, method, f(k * h, x))
        errs.append(abs(x[0] - math.sin(1.0)))
    assert abs(log_slope(1.0 / ns, errs) - 2.0) <= 0.3, errs
    assert errs[0] < 1e-3  # and the constant of the non-stiff case, not one that grows with |lam|


def test_the_error_estimate_is_the_local_error_on_a_time_dependent_problem():
    """h/6 (k1 - 2 k2 + k3) against a 3rd-order result: the second-order step's local error to leading
    order, df/dt included (k3 carries it too), shrinking as h^3."""
    f = prothero_robinson(-10.0)
    method = ROSENBROCK23.with_tolerances(1.0, 1.0)
    t0 = 0.3
    x0 = np.array([math.sin(t0)])
    hs = np.array([0.02, 0.01, 0.005])
    local, est = [], []
    for h in hs:
        x1, K = rk_step(f, t0, x0, h, method, f(t0, x0))
        local.append(math.sin(t0 + h) - x1[0])
        est.append(h * (K[1][0] - 2 * K[2][0] + K[3][0]) / 6)
    np.testing.assert_allclose(est, local, rtol=0.1)
    assert abs(log_slope(hs, np.abs(local)) - 3.0) <= 0.3


def test_the_time_derivative_never_looks_past_t_cap():
    """A step too short for a forward difference in t (h below sqrt(eps) t) ending on a breakpoint: backward."""
    seen = []
    f0 = prothero_robinson(-1e3)

    def f(t, x):
        seen.append(t)
        return f0(t, x)
    t, h = 1.0, 1e-9
    t_cap = math.nextafter(t + h, 0.0)
    x = np.array([math.sin(t)])
    x1, _ = rk_step(f, t, x, h, ROSENBROCK23, f(t, x), t_cap)
    assert max(seen) <= t_cap and min(seen) < t  # the backward probe
    assert abs(x1[0] - math.sin(t + h)) < 1e-15


def test_a_batch_step_equals_each_variant_alone():
    """x of shape (n, B): one Jacobian per variant (B, n, n), perturbed row by row for all columns at once."""
    rng = np.random.default_rng(3)
    k = np.array([1.0, 30.0, 2000.0])  # a stiffness per variant

    def f(t, x):  # a nonlinear pendulum-like pair with a stiff damping, broadcasting over the variants
        return np.array([x[1], -np.sin(x[0]) - k * x[1] + np.cos(3 * t)])
    x = rng.normal(size=(2, 3))
    xb, Kb = rk_step(f, 0.2, x, 0.05, ROSENBROCK23, f(0.2, x))
    for b in range(3):
        def fb(t, xs, b=b):
            return np.array([xs[1], -np.sin(xs[0]) - k[b] * xs[1] + np.cos(3 * t)])
        xa, Ka = rk_step(fb, 0.2, x[:, b], 0.05, ROSENBROCK23, fb(0.2, x[:, b]))
        np.testing.assert_allclose(xb[:, b], xa, rtol=1e-12, atol=1e-14)
        for kb, ka in zip(Kb, Ka):
            np.testing.assert_allclose(kb[:, b], ka, rtol=1e-12, atol=1e-12)
        e = error_norm(ROSENBROCK23, Kb, 0.05, x, xb, 1e-3, 1e-6, axis=0)[b]
        assert math.isclose(e, error_norm(ROSENBROCK23, Ka, 0.05, x[:, b], xa, 1e-3, 1e-6), rel_tol=1e-9)
    assert len({round(float(error_norm(ROSENBROCK23, Kb, 0.05, x, xb, 1e-3, 1e-6, axis=0)[b]), 6)
                for b in range(3)}) == 3  # the variants really differ


def test_a_probe_outside_the_domain_does_not_end_the_step():
    """sqrt(1 - x) just below x = 1: the Jacobian's forward probe is NaN; the step goes on (a W-method
    keeps its order with any J) and gives a finite, accurate state."""
    def f(t, x):
        with np.errstate(invalid="ignore"):
            return np.sqrt(1.0 - x)
    x = np.array([1.0 - 1e-12])
    x1, K = rk_step(f, 0.0, x, 1e-9, ROSENBROCK23, f(0.0, x))
    assert np.all(np.isfinite(x1)) and 0.0 < x1[0] - x[0] <= 1e-9 * math.sqrt(1e-12) * 1.01


# --- stiff systems against their exact or reference solutions --------------------------------------

# eigenvalues -1 and -1e4, symmetric: a contraction, so the global error is at most the sum of the local ones
A_STIFF = np.array([[-5000.5, 4999.5], [4999.5, -5000.5]])
X0_STIFF = np.array([1.0, 2.0])
STIFF_LINEAR = """\
    gflow: 1
    simulation: {{stop: 2.0, solver: {solver}, rtol: 1.0e-6, atol: 1.0e-9, output_step: {dt}}}
    blocks:
      zero: {{type: constant, value: 0.0}}
      ss:   {{type: state_space, a: [[-5000.5, 4999.5], [4999.5, -5000.5]], b: [0.0, 0.0],
              c: [[1.0, 0.0], [0.0, 1.0]], d: 0, x0: [1.0, 2.0]}}
    wires: [zero -> ss]
    log: [ss.y]
    """


def stiff_linear_exact(t):
    """expm(A t) x0 by A's eigenvectors (1, 1) (eigenvalue -1) and (1, -1) (eigenvalue -1e4), rows per time."""
    t = np.asarray(t)[:, None]
    return 1.5 * np.exp(-t) * np.array([1.0, 1.0]) - 0.5 * np.exp(-1e4 * t) * np.array([1.0, -1.0])


def stiff_linear_error(r) -> float:
    return float(np.max(np.linalg.norm(np.asarray(r["ss.y"]) - stiff_linear_exact(r.t), axis=1)))


def test_the_exact_solution_is_expm():
    ts = np.array([0.0, 1e-4, 3e-3, 0.5, 2.0])
    np.testing.assert_allclose(stiff_linear_exact(ts), [scipy.linalg.expm(A_STIFF * t) @ X0_STIFF for t in ts],
                               rtol=1e-12, atol=1e-14)


def local_tolerance_sum(r, rtol: float = 1e-6, atol: float = 1e-9, n: int = 2) -> float:
    """What the local errors add up to at most: each step's RMS norm <= 1 in units of atol + rtol |x|
    (|x| <= 2.5 here)."""
    return (r.stats.steps + 1) * math.sqrt(n) * (atol + rtol * 2.5)


def test_stiff_linear_system_against_expm_in_far_fewer_steps_than_rk45(tmp_path):
    r = model(tmp_path, STIFF_LINEAR.format(solver="rosenbrock23", dt=0.01)).run()
    ref = model(tmp_path, STIFF_LINEAR.format(solver="rk45", dt=0.01)).run()
    assert r.ok and ref.ok
    err = stiff_linear_error(r)
    assert err <= local_tolerance_sum(r), (err, r.stats.summary())
    assert stiff_linear_error(ref) <= local_tolerance_sum(ref)
    # rk45 is held to |h lambda| < ~3.3 by stability (6,000 steps); the stiff solver is not
    assert r.stats.steps * 20 < ref.stats.steps, (r.stats.summary(), ref.stats.summary())
    print(f"\nstiff linear: {r.stats.summary()}\n              {ref.stats.summary()}")


def test_dense_output_between_steps_is_as_accurate_as_the_steps(tmp_path):
    """Logged every 1 ms while the steps are 10-40 ms long: the interpolant at the output points (almost
    all inside steps) stays within the bound of the step ends."""
    r = model(tmp_path, STIFF_LINEAR.format(solver="rosenbrock23", dt=0.001)).run()
    assert len(r.t) == 2001 and r.stats.steps < 2001 / 10
    assert stiff_linear_error(r) <= local_tolerance_sum(r)
    # and at the step ends themselves the result is the same run's (dense output changes nothing)
    coarse = model(tmp_path, STIFF_LINEAR.format(solver="rosenbrock23", dt=0.01)).run()
    assert coarse.stats.steps == r.stats.steps
    np.testing.assert_allclose(np.asarray(r["ss.y"])[::10], np.asarray(coarse["ss.y"]), rtol=0, atol=1e-14)


ROBERTSON = """\
    gflow: 1
    name: robertson
    description: Robertson's chemical kinetics (Hairer & Wanner, Solving ODEs II, IV.1), stiff
    simulation: {stop: 40.0, solver: rosenbrock23, rtol: 1.0e-4, atol: 1.0e-10, output_step: 0.4}
    blocks:
      y1:  {type: integrator, x0: 1.0}
      y2:  {type: integrator, x0: 0.0}
      y3:  {type: integrator, x0: 0.0}
      p23: {type: product, ops: "**"}
      p22: {type: product, ops: "**"}
      a:   {type: gain, k: 0.04}
      b:   {type: gain, k: 1.0e4}
      c:   {type: gain, k: 3.0e7}
      d1:  {type: sum, signs: "+-"}
      d2:  {type: sum, signs: "+--"}
    wires:
      - y1 -> a
      - y2 -> p23.u1
      - y3 -> p23.u2
      - y2 -> p22.u1
      - y2 -> p22.u2
      - p23 -> b
      - p22 -> c
      - b -> d1.u1
      - a -> d1.u2
      - a -> d2.u1
      - b -> d2.u2
      - c -> d2.u3
      - d1 -> y1
      - d2 -> y2
      - c -> y3
    log: [y1.y, y2.y, y3.y]
    """


def robertson(t, y):
    return [-0.04 * y[0] + 1e4 * y[1] * y[2], 0.04 * y[0] - 1e4 * y[1] * y[2] - 3e7 * y[1] ** 2, 3e7 * y[1] ** 2]


def test_robertson_kinetics_against_radau(tmp_path):
    r = model(tmp_path, ROBERTSON).run()
    assert r.ok
    ref = solve_ivp(robertson, (0.0, 40.0), [1.0, 0.0, 0.0], method="Radau", rtol=1e-10, atol=1e-14, t_eval=r.t)
    got = np.array([r["y1.y"], r["y2.y"], r["y3.y"]])
    # a dissipative system: the global error stays at the local tolerance's scale, component by component
    bound = 10 * (1e-4 * np.abs(ref.y) + 1e-10)
    assert np.all(np.abs(got - ref.y) <= bound), np.max(np.abs(got - ref.y) / bound, axis=1)
    np.testing.assert_allclose(got.sum(axis=0), 1.0, atol=1e-9)  # mass is conserved: the y' sum to 0
    # J's eigenvalues reach -1e4 and beyond: an explicit method needs > 1e5 steps for 40 s
    assert r.stats.steps < 400, r.stats.summary()
    print(f"\nRobertson 0..40 s: {r.stats.summary()}")


# --- the paper's PID loops (derivative filter n = 1e4 rad/s) against Radau on a hand-written rhs ----

KP, KI, KD, N = 6.55, 149.36, 0.022, 1.0e4


@functools.lru_cache(maxsize=None)
def pid_loop_reference(vmax: float | None, kp: float = KP, kd: float = KD, stop: float = 2.0, dt: float = 1e-3):
    """beam.y of the loop of diagrams/maglev_pid*.yaml: states beam (x0, x1), integral of e (x2), filter (x3)."""
    def f(t, x):
        e = 1.0 - 337.5 * x[0]
        u = kp * e + KI * x[2] + kd * N * (e - x[3])
        if vmax is not None:
            u = min(max(u, -vmax), vmax)
        return [x[1], u - 5994.0 * x[0] - 8.1 * x[1], e, N * (e - x[3])]
    t = np.linspace(0.0, stop, int(round(stop / dt)) + 1)
    # rtol 1e-8: a reference 1e-9 mm from Radau's at 1e-10, at a quarter of the time
    sol = solve_ivp(f, (0.0, stop), np.zeros(4), method="Radau", rtol=1e-8, atol=1e-11, t_eval=t)
    return 337.5 * sol.y[0]


# a second-order method whose error is controlled per step: its global error on these
# lightly damped loops (2,000-4,000 steps) is a hundred local tolerances
GLOBAL_PER_LOCAL = 200


@pytest.mark.parametrize("name, vmax, settings", [
    ("maglev_pid.yaml", 12.0, {}),  # the file's rtol 1e-6, atol 1e-9, max_step 1 ms
    ("maglev_pid_unlimited.yaml", None, {"rtol": 1e-6, "atol": 1e-9, "output_step": 1e-3}),  # file: rtol 1e-8
])
def test_the_papers_pid_loops_against_radau(name, vmax, settings):
    r = gflow.load(os.path.join(DIAGRAMS, name), settings=dict(solver="rosenbrock23", **settings)).run()
    assert r.ok and len(r.t) == 2001
    y = r["beam.y"]
    err = np.max(np.abs(y - pid_loop_reference(vmax)))
    assert err <= GLOBAL_PER_LOCAL * 1e-6 * np.max(np.abs(y)), (err, r.stats.summary())
    print(f"\n{name}: {r.stats.summary()}; max |error| {err:.2g} mm")


def test_the_saturated_pid_loop_takes_a_twentieth_of_rk23s_steps():
    """At the default tolerances (rtol 1e-3, atol 1e-6, max_step span/50): rk23 is held near 2.5e-4 s by
    the filter's pole at -1e4 rad/s, the stiff solver only by the accuracy asked."""
    path = os.path.join(DIAGRAMS, "maglev_pid.yaml")
    loose = dict(rtol=1e-3, atol=1e-6, max_step=0.04)
    r = gflow.load(path, settings=dict(solver="rosenbrock23", **loose)).run()
    e = gflow.load(path, settings=dict(solver="rk23", **loose)).run()
    assert r.stats.steps * 20 < e.stats.steps, (r.stats.summary(), e.stats.summary())
    assert r.stats.max_step_used > 10 * e.stats.max_step_used
    ref = pid_loop_reference(12.0)
    # per-step control at rtol 1e-3: a few tenths of a percent of the response, as ode23s gives
    assert np.max(np.abs(r["beam.y"] - ref)) <= GLOBAL_PER_LOCAL * 1e-3 * 0.1
    print(f"\nmaglev_pid at rtol 1e-3: {r.stats.summary()}\n                         {e.stats.summary()}")


def test_a_batch_of_pid_variants_gives_what_each_gives_alone():
    """gflow.batch: the variants as columns of one state, one Jacobian per variant; each against Radau."""
    m = gflow.load(os.path.join(DIAGRAMS, "maglev_pid.yaml"), settings=dict(solver="rosenbrock23", stop=0.3))
    keys = ["pid.kp", "pid.kd"]
    variants = [{"pid.kp": kp, "pid.kd": kd} for kp in (3.0, 10.0) for kd in (0.01, 0.04)]
    targets = resolve_targets(m.checked, keys)
    items = list(enumerate(variants))
    outs, reports = run_variants(m.checked, targets, items, m.settings)
    assert [rep.batched for rep in reports] == [True]
    base = {t.atom: declared_values(m.checked, t.atom) for t in targets}
    for (i, v), o in zip(items, outs):
        alone = run_alone(m.checked, prepare_variant(m.checked, targets, i, v, base, m.settings.stop), m.settings)
        ref = pid_loop_reference(12.0, v["pid.kp"], v["pid.kd"], stop=0.3)
        assert o.batched and not o.error and not alone.error
        for res in (o.result, alone.result):
            y = res["beam.y"]
            assert np.max(np.abs(y - ref)) <= GLOBAL_PER_LOCAL * 1e-6 * np.max(np.abs(ref)), v
        # one step sequence for the batch, controlled by the worst variant
        assert o.result.stats.steps >= 0.98 * alone.result.stats.steps


# --- the engine's contract: statistics, failures, settings ------------------------------------------

def test_every_derivative_evaluation_is_counted():
    m = gflow.load(os.path.join(DIAGRAMS, "maglev_pid.yaml"), settings=dict(solver="rosenbrock23", stop=0.3))
    rhs = m.system.rhs
    calls = [0]

    def counting(t, x):
        calls[0] += 1
        return rhs(t, x)
    m.system.rhs = counting
    st = m.run().stats
    assert st.nfev == calls[0]
    # per trial step: the Jacobian's 4 columns, df/dt, F1 and F2 (F0 is the last step's F2)
    trials = st.steps + st.rejected
    assert 7 * trials <= st.nfev <= 7 * trials + 3


def test_a_nan_names_the_block_and_the_time(tmp_path):
    """x' = -sqrt(x), x(0) = 1: x = (1 - t/2)^2 reaches 0 at t = 2, where trial steps go negative."""
    r = model(tmp_path, """\
        gflow: 1
        simulation: {stop: 3.0, solver: rosenbrock23, rtol: 1.0e-6, atol: 1.0e-9}
        blocks:
          x:    {type: integrator, x0: 1.0}
          root: {type: math_function, function: sqrt}
          neg:  {type: gain, k: -1.0}
        wires: [x -> root, root -> neg, neg -> x]
        """).run()
    e = r.error
    assert isinstance(e, SolverError) and e.code == "E310" and e.block == "root" and "became NaN" in str(e)
    assert e.t == pytest.approx(2.0, abs=1e-3)
    ok = r.t < 1.99
    # f' < 0: a contraction, so the error is at most the sum of the local ones (each <= atol + rtol |x|)
    np.testing.assert_allclose(r["x.y"][ok], (1 - r.t[ok] / 2) ** 2, rtol=0, atol=(r.stats.steps + 1) * 1.001e-6)


def test_the_solver_is_known_to_settings_and_the_command_line(tmp_path, capsys):
    assert SOLVERS["rosenbrock23"] is ROSENBROCK23 and ROSENBROCK23.adaptive
    assert stepper(ROSENBROCK23).tab is ROSENBROCK23
    # rtol/atol/min_step/max_step apply: no E122
    m = model(tmp_path, """\
        gflow: 1
        simulation: {stop: 1.0, solver: rosenbrock23, rtol: 1.0e-5, atol: 1.0e-8, min_step: 1.0e-9, max_step: 0.1}
        blocks:
          one: {type: constant, value: 1.0}
          lag: {type: transfer_function, num: [1.0], den: [1.0, 1.0]}
        wires: [one -> lag]
        """)
    r = m.run()
    np.testing.assert_allclose(r["lag.y"], 1.0 - np.exp(-r.t), atol=2e-4)
    assert main(["run", "--help"]) == 0
    assert "rosenbrock23" in capsys.readouterr().out
    assert main(["run", os.path.join(DIAGRAMS, "maglev_pid.yaml"), "--solver", "rosenbrock23", "--stop", "0.1"]) == 0
    assert "solver rosenbrock23" in capsys.readouterr().out
