"""Continuous linear blocks against analytic responses, scipy.signal.lsim and python-control."""

import re

import numpy as np
import pytest

from helpers import codes, diagnostics, diagram, make, problems, result_of, run

TIGHT = dict(solver="rk45", rtol=1e-9, atol=1e-12)
# what rk45 at TIGHT and its cubic Hermite dense output between steps reproduce, per unit of signal
SOLVER_TOL = 1e-7
PLANT_NUM, PLANT_DEN = [337.5], [1.0, 8.1, 5994.0]  # the seed paper's beam, eq. 11


def freq_response(A, B, C, D, s):
    """C (sI - A)^-1 B + D at one complex frequency, from a block's linearize()."""
    n = A.shape[0]
    return (C @ np.linalg.solve(s * np.eye(n) - A, B) + D) if n else D


# --- integrator -----------------------------------------------------------------------------

def test_integrator_ramp_from_x0():
    r = run(diagram("""
        u: {type: constant, value: 2.5}
        i: {type: integrator, x0: -1.0}
    """, "- u -> i", stop=2.0, solver="rk4", step=0.01, output_step=0.1))
    np.testing.assert_allclose(r["i.y"], -1.0 + 2.5 * r.t, rtol=0, atol=1e-12)


def test_integrator_limits_hold_and_release_without_windup():
    # u = +1 until t = 1, then -1: the integral rises to the upper limit 0.5 at t = 0.5, is
    # held there, and leaves it at once when u turns negative (no windup), reaching the lower
    # limit -0.5 at t = 2.
    r = run(diagram("""
        u: {type: step, initial: 1.0, final: -1.0, t_step: 1.0}
        i: {type: integrator, lower: -0.5, upper: 0.5}
    """, "- u -> i", stop=3.0, solver="rk4", step=1e-3, output_step=0.01))
    t, y = r.t, r["i.y"]
    expected = np.where(t < 1.0, np.minimum(t, 0.5), np.maximum(0.5 - (t - 1.0), -0.5))
    assert y.max() <= 0.5 and y.min() >= -0.5
    np.testing.assert_allclose(y, expected, rtol=0, atol=2e-3)  # a state may pass a limit by one step
    # a wound-up state (1.0 at t = 1) would still hold the output at 0.5 at t = 1.5
    assert abs(y[np.searchsorted(t, 1.5)] - 0.0) < 2e-3


@pytest.mark.parametrize("solver", ["rk23", "rk45", "rosenbrock23"])
def test_a_variable_step_solver_stops_the_integral_at_its_limit(solver):
    """The same, with steps of up to 0.06 s (loose tolerances, a linear integrand): the stop is a
    mode, and the step that reaches a limit ends there (located), so the state is not carried
    past it and the reversal at t = 1 leaves the limit at once. Stopping at the step's end
    instead (no location) left the state 0.056 past 0.5, and the output at 0.5 until t = 1.05."""
    r = run(diagram("""
        u: {type: step, initial: 1.0, final: -1.0, t_step: 1.0}
        i: {type: integrator, lower: -0.5, upper: 0.5}
    """, "- u -> i", stop=3.0, solver=solver, rtol=1e-3, atol=1e-6, output_step=0.01))
    t, y = r.t, r["i.y"]
    expected = np.where(t < 1.0, np.minimum(t, 0.5), np.maximum(0.5 - (t - 1.0), -0.5))
    np.testing.assert_allclose(y, expected, rtol=0, atol=1e-9)
    assert r.stats.switches_located == 2 and r.stats.max_step_used > 0.05
    assert "2 mode switches located inside steps (each ended its step there)" in r.stats.summary()


def test_integrator_derivative_stops_only_when_pushing_outward():
    b = make("integrator", lower=-1.0, upper=2.0)
    blk, p = b.block, b.params
    at_top, at_bottom, inside = np.array([2.0]), np.array([-1.0]), np.array([0.3])
    assert blk.derivative(0, at_top, (3.0,), p)[0] == 0.0
    assert blk.derivative(0, at_top, (-3.0,), p)[0] == -3.0
    assert blk.derivative(0, at_bottom, (-3.0,), p)[0] == 0.0
    assert blk.derivative(0, at_bottom, (3.0,), p)[0] == 3.0
    assert blk.derivative(0, inside, (3.0,), p)[0] == 3.0
    # a batch of states and inputs through the same code
    x = np.array([[2.0, -1.0, 0.3]])
    np.testing.assert_array_equal(blk.derivative(0, x, (np.array([3.0, -3.0, -3.0]),), p), [[0.0, 0.0, -3.0]])
    np.testing.assert_array_equal(blk.output(0, np.array([[2.5, -4.0, 0.3]]), None, p), [2.0, -1.0, 0.3])


def test_integrator_rejects_inconsistent_limits():
    assert [n for n, _ in problems("integrator", lower=1.0, upper=1.0)] == ["lower"]
    assert [n for n, _ in problems("integrator", x0=3.0, upper=1.0)] == ["x0"]
    assert "E107" in codes(diagram("""
        u: {type: constant, value: 1}
        i: {type: integrator, x0: 3.0, upper: 1.0}
    """, "- u -> i", stop=1.0))


# --- derivative -----------------------------------------------------------------------------

def test_derivative_of_a_ramp_is_the_filtered_slope():
    n, slope = 50.0, 3.0
    r = run(diagram(f"""
        u: {{type: ramp, slope: {slope}}}
        d: {{type: derivative, n: {n}}}
    """, "- u -> d", stop=0.5, output_step=0.005, **TIGHT))
    np.testing.assert_allclose(r["d.y"], slope * (1 - np.exp(-n * r.t)), rtol=0, atol=slope * SOLVER_TOL)


def test_derivative_of_a_sine_matches_the_analytic_response():
    n, f = 200.0, 2.0
    w = 2 * np.pi * f
    r = run(diagram(f"""
        u: {{type: sine, frequency: {f}}}
        d: {{type: derivative, n: {n}}}
    """, "- u -> d", stop=1.0, output_step=0.002, **TIGHT))
    t = r.t
    # n s/(s+n) applied to sin(w t) from rest
    expected = n * w / (n ** 2 + w ** 2) * (n * np.cos(w * t) + w * np.sin(w * t) - n * np.exp(-n * t))
    np.testing.assert_allclose(r["d.y"], expected, rtol=0, atol=w * SOLVER_TOL)
    late = t > 0.2  # after the filter's transient: the true derivative w cos(w t), lagging by atan(w/n)
    np.testing.assert_allclose(r["d.y"][late], w * np.cos(w * t[late] - np.arctan(w / n)) * n / np.hypot(n, w),
                               rtol=0, atol=w * SOLVER_TOL)
    assert np.max(np.abs(r["d.y"][late] - w * np.cos(w * t[late]))) < 0.1 * w


def test_derivative_needs_its_bandwidth():
    found = diagnostics(diagram("""
        u: {type: constant, value: 1}
        d: {type: derivative}
    """, "- u -> d", stop=1.0))
    assert [dg.code for dg in found] == ["E105"] and "'n'" in found[0].what and "rad/s" in found[0].fix
    assert make("derivative", n=10.0).feedthrough


# --- transfer function ------------------------------------------------------------------------

def test_first_order_step_is_one_minus_exp():
    tau = 0.25
    r = run(diagram(f"""
        u: {{type: step}}
        g: {{type: transfer_function, num: [1], den: [{tau}, 1]}}
    """, "- u -> g", stop=2.0, output_step=0.01, **TIGHT))
    np.testing.assert_allclose(r["g.y"], 1 - np.exp(-r.t / tau), rtol=0, atol=SOLVER_TOL)


def test_paper_plant_step_matches_python_control():
    import control
    r = run(diagram(f"""
        u: {{type: step}}
        beam: {{type: transfer_function, num: {PLANT_NUM}, den: {PLANT_DEN}}}
    """, "- u -> beam", stop=1.5, output_step=0.001, **TIGHT))
    ref = control.step_response(control.tf(PLANT_NUM, PLANT_DEN), T=r.t)
    np.testing.assert_allclose(r["beam.y"], ref.outputs, rtol=0, atol=0.1 * SOLVER_TOL)  # y ~ 0.1 mm
    np.testing.assert_allclose(np.sort_complex(np.roots(PLANT_DEN)), [-4.05 - 77.31j, -4.05 + 77.31j],
                               atol=0.005)  # the poles the paper quotes


def test_biproper_transfer_function_has_feedthrough_and_jumps():
    # (s + 2)/(s + 1) = 1 + 1/(s + 1): a step gives 2 - exp(-t), 1 at t = 0
    r = run(diagram("""
        u: {type: step}
        g: {type: transfer_function, num: [1, 2], den: [1, 1]}
    """, "- u -> g", stop=3.0, output_step=0.01, **TIGHT))
    np.testing.assert_allclose(r["g.y"], 2 - np.exp(-r.t), rtol=0, atol=SOLVER_TOL)
    assert make("transfer_function", num=[1, 2], den=[1, 1]).feedthrough
    assert not make("transfer_function", num=[1], den=[1, 1]).feedthrough
    assert not make("transfer_function", num=[0, 0, 3], den=[0, 1, 1]).feedthrough  # leading zeros
    assert make("transfer_function", num=[4], den=[2]).n_states == 0


def test_transfer_function_rejects_improper_and_zero_denominator():
    found = diagnostics(diagram("""
        u: {type: step}
        g: {type: transfer_function, num: [1, 0], den: [1]}
        h: {type: transfer_function, num: [1], den: [0, 0]}
    """, "- u -> g\n- u -> h", stop=1.0))
    assert sorted(dg.code for dg in found) == ["E107", "E107"]
    text = " ".join(dg.what for dg in found)
    assert "improper" in text and "denominator is zero" in text


def test_transfer_function_linearize_is_exact():
    b = make("transfer_function", num=[2, 3, 1], den=[1, 0.5, 4, 2])
    for s in (0.3j, 1.5j, 1 + 5j):
        H = np.polyval([2, 3, 1], s) / np.polyval([1, 0.5, 4, 2], s)
        np.testing.assert_allclose(freq_response(*b.block.linearize(b.params), s)[0, 0], H, rtol=1e-12)


# --- zpk ----------------------------------------------------------------------------------------

def test_zpk_of_the_paper_plant_equals_the_transfer_function():
    import control
    poles = np.roots(PLANT_DEN)
    text = ", ".join(f"'{p.real:.17g}{p.imag:+.17g}j'" for p in poles)
    r = run(diagram(f"""
        u: {{type: step}}
        plant: {{type: zpk, poles: [{text}], gain: 337.5}}
    """, "- u -> plant", stop=1.0, output_step=0.001, **TIGHT))
    ref = control.step_response(control.tf(PLANT_NUM, PLANT_DEN), T=r.t)
    np.testing.assert_allclose(r["plant.y"], ref.outputs, rtol=0, atol=0.1 * SOLVER_TOL)


def test_zpk_reads_printed_poles_as_a_real_system():
    b = make("zpk", poles=["-4.05+77.31j", "-4.05-77.31j"], gain=337.5)
    A, B, C, D = b.block.linearize(b.params)
    assert A.dtype.kind == "f" and b.n_states == 2 and not b.feedthrough
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(A)), [-4.05 - 77.31j, -4.05 + 77.31j], rtol=1e-12)
    np.testing.assert_allclose(freq_response(A, B, C, D, 0.0)[0, 0], 337.5 / (4.05 ** 2 + 77.31 ** 2), rtol=1e-12)


def test_zpk_biproper_with_zeros():
    import control
    r = run(diagram("""
        u: {type: step}
        g: {type: zpk, zeros: [-2, '-1+3j', '-1-3j'], poles: [-1, -5, -10], gain: 0.5}
    """, "- u -> g", stop=3.0, output_step=0.01, **TIGHT))
    ref = control.step_response(control.zpk([-2, -1 + 3j, -1 - 3j], [-1, -5, -10], 0.5), T=r.t)
    np.testing.assert_allclose(r["g.y"], ref.outputs, rtol=0, atol=SOLVER_TOL)
    assert make("zpk", zeros=[-2], poles=[-1]).feedthrough
    assert not make("zpk", poles=[-1]).feedthrough


def test_zpk_validation():
    lonely = problems("zpk", poles=["-1+2j", -3])
    assert lonely and lonely[0][0] == "poles" and "conjugate" in lonely[0][1] and "-1-2j" in lonely[0][1]
    assert problems("zpk", zeros=[-1, -2], poles=[-3])[0][0] == "zeros"
    assert problems("zpk", poles=["-1+2j", "-1-2j", "-1+2j", "-1-2j"]) == []  # repeated pairs are fine
    assert problems("zpk", poles=["-1+2j", "-1+2j"])[0][0] == "poles"


# --- state space ----------------------------------------------------------------------------------

def test_state_space_matches_lsim_with_initial_state():
    from scipy import signal
    # mass-spring-damper m x'' + c x' + k x = F: m = 1, c = 0.4, k = 9; output the position
    a, b, c = [[0, 1], [-9, -0.4]], [[0], [1]], [[1, 0]]
    r = run(diagram(f"""
        u: {{type: sine, amplitude: 2, frequency: 0.7}}
        msd: {{type: state_space, a: {a}, b: {b}, c: {c}, x0: [0.5, -1]}}
    """, "- u -> msd", stop=5.0, output_step=0.005, **TIGHT))
    fine = np.linspace(0, 5.0, 20 * (len(r.t) - 1) + 1)  # lsim interpolates u linearly: sample it finely
    u = 2 * np.sin(2 * np.pi * 0.7 * fine)
    _, y, _ = signal.lsim((np.array(a, float), np.array(b, float), np.array(c, float), [[0.0]]), u, fine,
                          X0=[0.5, -1], interp=True)
    np.testing.assert_allclose(r["msd.y"], y[::20], rtol=0, atol=SOLVER_TOL)


def test_state_space_flat_b_is_a_column_and_d_gives_feedthrough():
    b = make("state_space", a=[[0, 1], [-2, -3]], b=[0, 1], c=[1, 0])
    assert b.params.b.shape == (2, 1) and not b.feedthrough and b.n_states == 2
    assert make("state_space", a=[[-1]], b=[[1]], c=[[1]], d=0.5).feedthrough
    assert b.block.output(0, np.array([0.25, 7.0]), None, b.params) == 0.25


def test_state_space_vector_signals_match_python_control():
    import control
    # ss1 has one input and two outputs (y a vector of 2); ss2 takes that vector (b: 2 columns)
    a1, b1, c1 = [[-1, 0], [0, -2]], [[1], [1]], [[1, 0], [0, 1]]
    a2, b2, c2, d2 = [[-3]], [[1, 2]], [[1]], [[0.5, -0.25]]
    r = run(diagram(f"""
        u: {{type: step}}
        ss1: {{type: state_space, a: {a1}, b: {b1}, c: {c1}}}
        ss2: {{type: state_space, a: {a2}, b: {b2}, c: {c2}, d: {d2}}}
    """, "- u -> ss1\n- ss1 -> ss2", stop=4.0, output_step=0.01, **TIGHT))
    s1, s2 = control.ss(a1, b1, c1, np.zeros((2, 1))), control.ss(a2, b2, c2, d2)
    ref1 = control.step_response(s1, T=r.t).outputs          # (2, 1, T) -> both channels
    ref2 = control.step_response(control.series(s1, s2), T=r.t).outputs
    assert r["ss1.y"].shape == (len(r.t), 2)
    np.testing.assert_allclose(r["ss1.y"], np.squeeze(ref1).T, rtol=0, atol=SOLVER_TOL)
    np.testing.assert_allclose(r["ss2.y"], np.squeeze(ref2), rtol=0, atol=SOLVER_TOL)


def test_state_space_size_errors_are_precise():
    def named(**raw):
        return [(n, what.split(" / ")[0]) for n, what in problems("state_space", **raw)]

    assert named(a=[[1, 2]], b=[[1]], c=[[1]]) == [("a", "a must be square; it is 1x2")]
    assert named(a=[[0, 1], [1, 0]], b=[[1], [1], [1]], c=[[1, 0]]) == [("b", "b has 3 rows but a is 2x2")]
    assert named(a=[[0, 1], [1, 0]], b=[[1], [1]], c=[[1, 0, 0]]) == [("c", "c has 3 columns but a is 2x2")]
    assert named(a=[[-1]], b=[[1]], c=[[1]], d=[[1, 2]]) == \
        [("d", "d is 1x2 but the system has 1 output(s) and 1 input(s)")]
    assert named(a=[[-1]], b=[[1]], c=[[1]], x0=[1, 2]) == [("x0", "x0 has 2 values but the system has 1 states")]
    assert named(a=[], b=[], c=[])[0][0] == "a"
    assert [dg.code for dg in diagnostics(diagram("""
        u: {type: step}
        g: {type: state_space, a: [[1, 2]], b: [[1]]}
    """, "- u -> g", stop=1.0))] == ["E105"]  # c missing: reported before the sizes


def test_state_space_linearize_returns_its_matrices():
    b = make("state_space", a=[[0, 1], [-2, -3]], b=[[0], [1]], c=[[1, 0]], d=[[0.1]])
    A, B, C, D = b.block.linearize(b.params)
    np.testing.assert_array_equal(A, [[0, 1], [-2, -3]])
    np.testing.assert_array_equal(B, [[0], [1]])
    np.testing.assert_array_equal(C, [[1, 0]])
    np.testing.assert_array_equal(D, [[0.1]])


def test_integrator_and_derivative_linearize_exactly():
    i = make("integrator")
    d = make("derivative", n=40.0)
    for s in (0.5j, 3j, 2 + 1j):
        np.testing.assert_allclose(freq_response(*i.block.linearize(i.params), s)[0, 0], 1 / s, rtol=1e-12)
        np.testing.assert_allclose(freq_response(*d.block.linearize(d.params), s)[0, 0], 40 * s / (s + 40),
                                   rtol=1e-12)


# --- transport delay ----------------------------------------------------------------------------

def test_transport_delay_of_a_sine_is_the_shifted_sine():
    """On the steps' own points the delayed value is recorded, not interpolated: rounding only."""
    r = run(diagram("""
        s: {type: sine, frequency: 1.0, phase: 0.3}
        d: {type: transport_delay, delay: 0.25, initial: -2.0}
    """, "- s -> d", stop=2.0, solver="rk4", step=1e-3, output_step=1e-3))
    t = r.t
    want = np.where(t >= 0.25, np.sin(2 * np.pi * (t - 0.25) + 0.3), -2.0)
    np.testing.assert_allclose(r["d.y"], want, rtol=0, atol=1e-12)


def test_a_delayed_sampled_signal_keeps_its_jumps():
    """A digital controller's output delayed (a zero-order hold's staircase, 3 ms later), rk45:
    both sides of each hit's jump are recorded and a step lands on each echo, so the delayed
    staircase is exact, without a rejected step (spread over the step before each hit, it was
    0.25 off and cost 26 rejected steps)."""
    r = run(diagram("""
        w: {type: sine, frequency: 5.0}
        h: {type: zero_order_hold, sample_time: 0.01}
        d: {type: transport_delay, delay: 0.003}
        p: {type: transfer_function, num: [1.0], den: [0.01, 1.0]}
    """, "- w -> h\n- h -> d\n- d -> p", stop=0.1, solver="rk45", rtol=1e-6, atol=1e-9, output_step=5e-4))
    t = r.t
    held = np.sin(2 * np.pi * 5 * np.floor((t - 0.003) / 0.01 + 1e-9) * 0.01)
    np.testing.assert_allclose(r["d.y"], np.where(t >= 0.003 - 1e-12, held, 0.0), rtol=0, atol=1e-12)
    assert r.stats.rejected == 0


def test_transport_delay_interpolates_between_adaptive_steps():
    """Between recorded points the output is linear: its error is at most h^2/8 max|u''| for steps of h."""
    h = 0.01
    r = run(diagram("""
        s: {type: sine, frequency: 1.0}
        d: {type: transport_delay, delay: 0.123}
    """, "- s -> d", stop=2.0, solver="rk45", rtol=1e-9, atol=1e-12, max_step=h, output_step=1e-3))
    t = r.t
    want = np.where(t >= 0.123, np.sin(2 * np.pi * (t - 0.123)), 0.0)
    err = np.max(np.abs(r["d.y"] - want))
    assert err <= h * h / 8 * (2 * np.pi) ** 2 * 1.01
    assert err > 1e-7  # the interpolation shows: the test measures the block, not a coincidence


@pytest.mark.parametrize("interpolation,tol", [("linear", 1e-8), ("pchip", 2e-6)])
def test_transport_delay_solves_a_delay_differential_equation(interpolation, tol):
    """x' = -x(t - 1), x = 1 for t <= 0: by the method of steps x = 1 - t on [0, 1] and
    1 - t + (t - 1)^2 / 2 on [1, 2]; the delay breaks what would otherwise be a loop. The
    history is straight with a kink at t = 1: linear interpolation is exact, PCHIP averages the
    slope there over the neighbouring steps (an error of order h^2 jump(x''), at t = 2 only)."""
    r = run(diagram(f"""
        d: {{type: transport_delay, delay: 1.0, initial: 1.0, interpolation: {interpolation}}}
        k: {{type: gain, k: -1.0}}
        x: {{type: integrator, x0: 1.0}}
    """, "- x -> d\n- d -> k\n- k -> x", stop=2.0, solver="rk45", rtol=1e-10, atol=1e-12, max_step=0.05))
    t = r.t
    want = np.where(t <= 1.0, 1.0 - t, 1.0 - t + (t - 1.0) ** 2 / 2)
    np.testing.assert_allclose(r["x.y"], want, rtol=0, atol=tol)


def test_transport_delay_breaks_an_algebraic_loop():
    """y = u(t - T) does not read the current input: a gain fed back through it is not a loop (E201).
    Its jumps come out as jumps, one delay later, on the steps the engine lands there (times in
    binary fractions, so that t - delay is exact and 'at the jump' means one thing)."""
    text = diagram("""
        r: {type: constant, value: 1.0}
        e: {type: sum, signs: "+-"}
        g: {type: gain, k: 0.5}
        d: {type: transport_delay, delay: 0.125}
    """, "- r -> e.u1\n- d -> e.u2\n- e -> g\n- g -> d", stop=1.25, solver="rk4", step=0.015625,
        output_step=0.015625)
    assert codes(text) == []
    r = run(text)
    # g(t) = 0.5 (1 - g(t - 0.125)): a geometric series, one term more every 0.125 s
    k = np.floor(r.t / 0.125)
    want = 0.5 * sum((-0.5) ** j * (k >= j) for j in range(12))
    np.testing.assert_allclose(r["g.y"], want, rtol=0, atol=1e-12)


def test_a_transport_delay_buffer_too_small_stops_the_run_saying_how_large():
    r = result_of(diagram("""
        s: {type: sine, frequency: 1.0}
        d: {type: transport_delay, delay: 0.5, buffer_size: 100}
    """, "- s -> d", stop=1.0, solver="rk4", step=1e-3))
    e = r.error
    assert e is not None and e.block == "d" and e.code == "E301"
    need = int(re.search(r"raise buffer_size \(to about (\d+) at these steps\)", str(e)).group(1))
    assert 500 <= need <= 1100 and 0.5 <= e.t < 0.61  # 0.5 s of 1 ms steps, with room to spare
    assert len(r.t) > 0 and r.t[-1] < 0.61  # what ran until then is kept


def test_transport_delay_records_one_point_per_instant():
    info = make("transport_delay", delay=0.1, buffer_size=4)
    blk, p = info.block, info.params
    z = blk.update(0.0, info.x0.copy(), (1.0,), p)
    z = blk.update(0.0, z, (2.0,), p)  # an event at the same instant: replaces, does not add
    z = blk.update(0.05, z, (3.0,), p)
    assert z[0] == 2 and blk.output(0.125, z, None, p) == pytest.approx(2.5)
    for k in range(6):  # round the ring: the newest 4 points stay
        z = blk.update(0.1 + 0.01 * k, z, (10.0 + k,), p)
    assert z[0] == 4
    assert blk.output(0.225, z, None, p) == pytest.approx(12.5)  # between the two oldest points kept
    with pytest.raises(ValueError, match="no longer reaches back"):
        blk.output(0.2, z, None, p)


@pytest.mark.parametrize("order", [1, 3, 5, 8])
def test_transport_delay_linearizes_to_the_pade_approximant_of_python_control(order):
    import control
    info = make("transport_delay", delay=0.2, pade_order=order)
    A, B, C, D = info.block.linearize(info.params)
    num, den = control.pade(0.2, order)
    want = control.tf(num, den)
    for w in (0.1, 3.0, 20.0):
        np.testing.assert_allclose(freq_response(A, B, C, D, 1j * w)[0, 0], complex(want(1j * w)), rtol=1e-9)
    assert abs(freq_response(A, B, C, D, 1j * 3.0)[0, 0]) == pytest.approx(1.0)  # all-pass
