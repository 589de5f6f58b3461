"""PID and lead-lag against analytic responses, their difference equations and python-control loops."""

import numpy as np
import pytest

from helpers import diagnostics, diagram, make, problems, run

TIGHT = dict(solver="rk45", rtol=1e-9, atol=1e-12)
SOLVER_TOL = 1e-7  # rk45 at TIGHT with dense output, per unit of signal
PLANT_NUM, PLANT_DEN = [337.5], [1.0, 8.1, 5994.0]
KP, KI, KD = 6.55, 149.36, 0.022  # the seed paper's PID, eq. 13


def loop(controller: str, **sim) -> str:
    """Unity feedback of the paper's beam under a controller block named c."""
    return diagram(f"""
        r: {{type: step}}
        e: {{type: sum, signs: "+-"}}
        c: {controller}
        beam: {{type: transfer_function, num: {PLANT_NUM}, den: {PLANT_DEN}}}
    """, "- r -> e.u1\n- beam -> e.u2\n- e -> c\n- c -> beam", **sim)


# --- continuous PID -----------------------------------------------------------------------------

def test_integral_action_is_a_ramp_of_ki_e():
    r = run(diagram("""
        e: {type: constant, value: 0.4}
        c: {type: pid, ki: 25.0}
    """, "- e -> c", stop=1.0, solver="rk4", step=0.01, output_step=0.05))
    np.testing.assert_allclose(r["c.y"], 25.0 * 0.4 * r.t, rtol=0, atol=1e-12)


def test_proportional_and_filtered_derivative_of_a_ramp():
    kp, kd, n, slope = 2.0, 0.5, 40.0, 3.0
    r = run(diagram(f"""
        e: {{type: ramp, slope: {slope}}}
        c: {{type: pid, kp: {kp}, kd: {kd}, n: {n}}}
    """, "- e -> c", stop=0.5, output_step=0.005, **TIGHT))
    t = r.t
    # kd s/(1 + s/n) on a ramp a t: kd a (1 - exp(-n t))
    np.testing.assert_allclose(r["c.y"], kp * slope * t + kd * slope * (1 - np.exp(-n * t)),
                               rtol=0, atol=10 * SOLVER_TOL)


def test_pid_feedthrough_follows_its_gains():
    assert make("pid", kp=1.0).feedthrough
    assert make("pid", kd=1.0, n=100.0).feedthrough
    assert not make("pid", ki=3.0).feedthrough  # a pure integral breaks an algebraic loop
    assert make("pid", ki=3.0).n_states == 1 and make("pid", ki=3.0, kd=1.0, n=10.0).n_states == 2


def test_closed_maglev_pid_loop_matches_python_control():
    import control
    n = 1e4
    r = run(loop(f"{{type: pid, kp: {KP}, ki: {KI}, kd: {KD}, n: {n}}}", stop=1.0, solver="rk45",
                 rtol=1e-8, atol=1e-10, output_step=1e-3))
    s = control.tf("s")
    closed = control.feedback((KP + KI / s + KD * s / (1 + s / n)) * control.tf(PLANT_NUM, PLANT_DEN), 1)
    ref = control.step_response(closed, T=r.t)
    np.testing.assert_allclose(r["beam.y"], ref.outputs, rtol=0, atol=1e-6)
    assert abs(r["beam.y"][-1] - 1.0) < 0.02  # integral action: it settles on the reference
    # the printed controller, with a pure derivative, is reproduced to within 0.1 % of the step
    pure = control.step_response(control.feedback((KP + KI / s + KD * s) * control.tf(PLANT_NUM, PLANT_DEN), 1),
                                 T=r.t).outputs
    assert 1e-5 < np.max(np.abs(r["beam.y"] - pure)) < 1e-3


def test_pid_linearize_is_the_parallel_form():
    b = make("pid", kp=KP, ki=KI, kd=KD, n=3e4)
    A, B, C, D = b.block.linearize(b.params)
    for s in (0.5j, 20j, 1e3j, 1e5j):
        H = (C @ np.linalg.solve(s * np.eye(A.shape[0]) - A, B) + D)[0, 0]
        np.testing.assert_allclose(H, KP + KI / s + KD * s / (1 + s / 3e4), rtol=1e-12)


# --- limits and anti-windup ----------------------------------------------------------------------

def open_loop_pi(mode: str, extra: str = "") -> dict:
    """PI (kp = ki = 1, upper 3) on an error +1 until t = 3, then -1."""
    r = run(diagram(f"""
        e: {{type: step, initial: 1.0, final: -1.0, t_step: 3.0}}
        c: {{type: pid, kp: 1.0, ki: 1.0, upper: 3.0, anti_windup: {mode}{extra}}}
    """, "- e -> c", stop=4.0, solver="rk4", step=1e-3, output_step=0.01))
    return r


def test_clamping_stops_the_integrator_at_the_limit():
    r = open_loop_pi("clamping")
    t, y = r.t, r["c.y"]
    # y = 1 + t until it reaches 3 at t = 2; the integral stays at 2 while limited; after the
    # error turns to -1 at t = 3: y = -1 + 2 - (t - 3)
    expected = np.where(t < 3.0, np.minimum(1.0 + t, 3.0), 4.0 - t)
    np.testing.assert_allclose(y, expected, rtol=0, atol=2e-3)


@pytest.mark.parametrize("solver", ["rk23", "rk45", "rosenbrock23"])
def test_a_variable_step_solver_clamps_where_the_output_reaches_the_limit(solver):
    """The clamp is a mode held over each step; the step in which it switches ends at the switch,
    located on the step's dense output, so the integral stops at 2 (not up to a step later: 0.08
    too far at these steps)."""
    r = run(diagram("""
        e: {type: step, initial: 1.0, final: -1.0, t_step: 3.0}
        c: {type: pid, kp: 1.0, ki: 1.0, upper: 3.0, anti_windup: clamping}
    """, "- e -> c", stop=4.0, solver=solver, rtol=1e-6, atol=1e-9, output_step=0.01))
    t, y = r.t, r["c.y"]
    expected = np.where(t < 3.0, np.minimum(1.0 + t, 3.0), 4.0 - t)
    np.testing.assert_allclose(y, expected, rtol=0, atol=1e-9)
    assert r.stats.switches_located == 1 and r.stats.max_step_used > 0.05  # one switch, at t = 2
    assert "1 mode switch located inside a step" in r.stats.summary()


def test_without_anti_windup_the_integrator_winds_up():
    r = open_loop_pi("none")
    t, y = r.t, r["c.y"]
    expected = np.where(t < 3.0, np.minimum(1.0 + t, 3.0), np.minimum(5.0 - t, 3.0))  # integral 3 at t = 3
    np.testing.assert_allclose(y, expected, rtol=0, atol=2e-3)


def test_back_calculation_tracks_the_limit():
    kb = 5.0
    r = open_loop_pi("back_calculation", f", kb: {kb}")
    t, y = r.t, r["c.y"]
    # while limited: I' = 1 + kb (3 - (1 + I)), from I = 2 at t = 2: I = 2 + (1 - exp(-kb (t - 2))) / kb
    i3 = 2 + (1 - np.exp(-kb)) / kb
    after = t > 3.0 + 1e-9
    np.testing.assert_allclose(y[after], np.minimum(-1.0 + i3 - (t[after] - 3.0), 3.0), rtol=0, atol=2e-3)


def test_anti_windup_reduces_overshoot_in_a_saturating_loop():
    # PI on 1/(s + 1) with the output limited to 1.2 (1 is needed at rest): the output stays
    # at the limit for a while, long enough for an unprotected integral to wind up.
    def overshoot(mode: str, extra: str = "") -> float:
        r = run(diagram(f"""
            r: {{type: step}}
            e: {{type: sum, signs: "+-"}}
            c: {{type: pid, kp: 1.0, ki: 5.0, lower: -1.2, upper: 1.2, anti_windup: {mode}{extra}}}
            plant: {{type: transfer_function, num: [1], den: [1, 1]}}
        """, "- r -> e.u1\n- plant -> e.u2\n- e -> c\n- c -> plant", stop=6.0, solver="rk4", step=2e-3,
            output_step=1e-2))
        assert r["c.y"].max() == 1.2  # the limit is reached and holds
        return float(r["plant.y"].max() - 1.0)

    windup, clamped, tracked = overshoot("none"), overshoot("clamping"), overshoot("back_calculation", ", kb: 5")
    assert windup > 0.15
    assert 0 < clamped < 0.3 * windup and 0 < tracked < 0.3 * windup


def _sliding_reference(kp, ki, kd, n, hi, r, stop, h):
    """The paper's PID on the beam, output limited to +-hi, clamping decided at every evaluation:
    a hand-written fixed-step RK4 (at a small step that is the sliding motion, to O(h))."""
    def f(I, xf, z1, z2):
        e = r - 337.5 * z1
        v = I + kp * e + kd * n * (e - xf)
        rate = ki * e
        dI = 0.0 if (v > hi and rate > 0) or (v < -hi and rate < 0) else rate
        return dI, n * (e - xf), z2, -5994.0 * z1 - 8.1 * z2 + (-hi if v < -hi else hi if v > hi else v)
    s, ys, every = (0.0, 0.0, 0.0, 0.0), [0.0], round(1e-3 / h)
    for k in range(round(stop / h)):
        k1 = f(*s)
        k2 = f(*[a + 0.5 * h * b for a, b in zip(s, k1)])
        k3 = f(*[a + 0.5 * h * b for a, b in zip(s, k2)])
        k4 = f(*[a + h * b for a, b in zip(s, k3)])
        s = tuple(a + h / 6 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(s, k1, k2, k3, k4))
        if (k + 1) % every == 0:
            ys.append(337.5 * s[2])
    return np.array(ys)


def _peak_per_integral_offset(kp, ki, kd, n):
    """The largest |beam.y| the paper's unclipped PID loop (r = 0) gives from a unit offset of the
    PID's integral state: states I, xf (derivative filter), z1, z2 (the beam's companion form)."""
    import control
    a = np.array([[0.0, 0.0, -ki * 337.5, 0.0],
                  [0.0, -n, -n * 337.5, 0.0],
                  [0.0, 0.0, 0.0, 1.0],
                  [1.0, -kd * n, -(kp + kd * n) * 337.5 - 5994.0, -8.1]])
    loop = control.ss(a, np.zeros((4, 1)), [[0.0, 0.0, 337.5, 0.0]], 0.0)
    t = np.linspace(0.0, 1.0, 100001)
    return np.max(np.abs(control.initial_response(loop, t, X0=[1.0, 0.0, 0.0, 0.0]).outputs))


def test_clamping_slides_along_a_limit_without_chatter():
    """A setpoint the limited output cannot reach (0.1 mm needs 1.8 V; the limit is 1 V): the
    unclipped output slides along the limit while the beam settles. The clamp is a mode held over
    each step, so rk45 at tight tolerances takes about the steps of the unprotected loop (deciding
    it at every stage took 30 times as many), and the response is the sliding one to O(step)."""
    stop, hi = 0.5, 1.0
    pid = f"{{type: pid, kp: {KP}, ki: {KI}, kd: {KD}, n: 1.0e4, lower: {-hi}, upper: {hi}, anti_windup: "
    runs = {}
    for mode in ("clamping", "none"):
        d = diagram(f"""
            r: {{type: step, final: 0.1}}
            e: {{type: sum, signs: "+-"}}
            c: {pid}{mode}}}
            beam: {{type: transfer_function, num: {PLANT_NUM}, den: {PLANT_DEN}}}
        """, "- r -> e.u1\n- beam -> e.u2\n- e -> c\n- c -> beam", stop=stop, solver="rk45",
            rtol=1e-8, atol=1e-10, output_step=1e-3)
        runs[mode] = run(d)
    clamped = runs["clamping"]
    assert clamped.stats.steps + clamped.stats.rejected < 1.5 * (runs["none"].stats.steps + runs["none"].stats.rejected)
    assert clamped["c.y"].max() == hi and np.sum(clamped["c.y"] == hi) > 300  # it does sit at the limit
    # sliding, the clamp flips at the start of steps that began with a flip: those steps keep it
    # held rather than end at each flip (which would take steps of 1e-9 of a step)
    assert clamped.stats.tiny_steps == 0 and clamped.stats.switches_located < 100
    ref = _sliding_reference(KP, KI, KD, 1.0e4, hi, 0.1, stop, 1e-5)
    # The method's error: sliding, each step holds one mode over its whole length, so the
    # integral leaves the sliding one by at most ki |e| h (e <= r = 0.1 on the way up, h the
    # longest step taken); where the output leaves the limit, that offset of the integral
    # decays through the linear loop, whose largest response of beam.y to a unit offset of
    # the integral is peak_per_offset (python-control). Which step the offset is left by
    # depends on rounding (3e-6 on one machine, 1.5e-4 on another, the same packages); the
    # bound holds for any, with a margin of 1.2 for the reference's own O(1e-5) error.
    err = np.max(np.abs(clamped["beam.y"] - ref))
    bound = 1.2 * _peak_per_integral_offset(KP, KI, KD, 1.0e4) * KI * 0.1 * clamped.stats.max_step_used
    assert err < bound
    assert np.max(np.abs(runs["none"]["beam.y"] - ref)) > 20 * err  # the reference tells windup apart


def test_limits_clip_the_output_and_windup_derivative_is_zero_only_outward():
    b = make("pid", kp=1.0, ki=2.0, lower=-1.0, upper=1.0)
    blk, p = b.block, b.params
    x = np.array([5.0])  # integral far above the limit
    assert blk.output(0, x, (0.5,), p) == 1.0
    assert blk.derivative(0, x, (0.5,), p)[0] == 0.0          # pushing further out: stopped
    assert blk.derivative(0, x, (-0.5,), p)[0] == -1.0        # coming back: integrates
    assert blk.derivative(0, -x, (-0.5,), p)[0] == 0.0
    # a batch of variants through the same code
    xs = np.array([[5.0, 5.0, 0.0]])
    np.testing.assert_array_equal(blk.derivative(0, xs, (np.array([0.5, -0.5, 0.5]),), p), [[0.0, -1.0, 1.0]])


# --- setpoint weighting ----------------------------------------------------------------------------

def test_setpoint_weighting_switches_to_r_and_ym():
    kp, ki, kd, n = 2.0, 3.0, 0.5, 50.0
    r = run(diagram(f"""
        r: {{type: step, final: 2.0}}
        ym: {{type: constant, value: 0.5}}
        c: {{type: pid, kp: {kp}, ki: {ki}, kd: {kd}, n: {n}, setpoint_weighting: true, b: 0.25, c: 0.25}}
    """, "- r -> c.r\n- ym -> c.ym", stop=0.5, output_step=0.005, **TIGHT))
    t = r.t
    # P on 0.25*2 - 0.5 = 0; I on 2 - 0.5 = 1.5; D on a constant 0 (c r - ym = 0): nothing
    np.testing.assert_allclose(r["c.y"], ki * 1.5 * t, rtol=0, atol=10 * SOLVER_TOL)
    assert [p.name for p in make("pid", kp=1.0, setpoint_weighting=True).inputs] == ["r", "ym"]


def test_unit_weights_equal_the_error_form():
    args = dict(kp=2.0, ki=3.0, kd=0.5, n=50.0)
    one = make("pid", **args)
    two = make("pid", **args, setpoint_weighting=True)
    x = np.array([0.3, -0.2])
    assert one.block.output(0, x, (1.5,), one.params) == two.block.output(0, x, (2.0, 0.5), two.params)
    np.testing.assert_array_equal(one.block.derivative(0, x, (1.5,), one.params),
                                  two.block.derivative(0, x, (2.0, 0.5), two.params))


# --- the sampled PID ------------------------------------------------------------------------------

def pid_difference_equation(e, kp, ki, kd, n, T, lower=-np.inf, upper=np.inf):
    """The backward-Euler PID with clamping, written out sample by sample."""
    I = D = e_prev = 0.0
    out = []
    for ek in e:
        i_new = I + ki * T * ek
        d = (D + kd * n * (ek - e_prev)) / (1 + n * T)
        v = kp * ek + i_new + d
        out.append(min(max(v, lower), upper))
        pushing = (v > upper and ki * ek > 0) or (v < lower and ki * ek < 0)
        I, D, e_prev = (I if pushing else i_new), d, ek
    return np.array(out)


@pytest.mark.parametrize("limits", [{}, {"lower": -0.8, "upper": 1.2}])
def test_sampled_pid_follows_its_difference_equation(limits):
    kp, ki, kd, n, Ts = 1.5, 4.0, 0.05, 30.0, 0.02
    lim = "".join(f", {k}: {v}" for k, v in limits.items())
    r = run(diagram(f"""
        e: {{type: sine, frequency: 1.5, amplitude: 0.7, offset: 0.2}}
        c: {{type: pid, kp: {kp}, ki: {ki}, kd: {kd}, n: {n}, sample_time: {Ts}{lim}}}
    """, "- e -> c", stop=2.0, solver="rk4", step=Ts, output_step=Ts))
    e = 0.2 + 0.7 * np.sin(2 * np.pi * 1.5 * r.t)
    expected = pid_difference_equation(e, kp, ki, kd, n, Ts, **limits)
    np.testing.assert_allclose(r["c.y"], expected, rtol=0, atol=1e-12)
    if limits:
        assert expected.max() == 1.2  # the limit is actually reached


def test_sampled_pid_equals_its_z_transfer_function():
    from scipy import signal
    kp, ki, kd, n, Ts = 1.5, 4.0, 0.05, 30.0, 0.02
    b = make("pid", kp=kp, ki=ki, kd=kd, n=n, sample_time=Ts)
    A, B, C, D = b.block.linearize(b.params)
    # kp + ki T z/(z - 1) + kd n (z - 1)/((1 + n T) z - 1)
    for w in (0.5, 10.0, 100.0):
        z = np.exp(1j * w * Ts)
        H = kp + ki * Ts * z / (z - 1) + kd * n * (z - 1) / ((1 + n * Ts) * z - 1)
        np.testing.assert_allclose((C @ np.linalg.solve(z * np.eye(3) - A, B) + D)[0, 0], H, rtol=1e-10)
    e = np.sin(np.arange(50) * 0.3)
    _, y, _ = signal.dlsim((A, B, C, D, Ts), e)
    np.testing.assert_allclose(y[:, 0], pid_difference_equation(e, kp, ki, kd, n, Ts), rtol=0, atol=1e-12)


def test_sampled_pid_on_the_beam_equals_the_zoh_discretised_loop():
    # a sampled controller on the continuous beam: at the hits the loop is exactly the
    # zero-order-hold discretisation of the plant in feedback with the PID's z-transfer function
    import control
    Ts, n = 1e-3, 1e4
    r = run(loop(f"{{type: pid, kp: {KP}, ki: {KI}, kd: {KD}, n: {n}, sample_time: {Ts}}}", stop=1.0,
                 output_step=Ts, **TIGHT))
    z = control.tf([1, 0], [1], Ts)
    pid = KP + KI * Ts * z / (z - 1) + KD * n * (z - 1) / ((1 + n * Ts) * z - 1)
    closed = control.feedback(pid * control.c2d(control.tf(PLANT_NUM, PLANT_DEN), Ts, "zoh"), 1)
    np.testing.assert_allclose(r["beam.y"], control.step_response(closed, T=r.t).outputs, rtol=0, atol=1e-8)


def test_sampled_pid_without_n_is_a_backward_difference():
    b = make("pid", kd=0.1, sample_time=0.01, offset=0.005)
    blk, p = b.block, b.params
    assert b.timing == (0.01, 0.005)
    z = blk.initial_state(p)
    y0 = blk.output(0, z, (1.0,), p)
    z = blk.update(0, z, (1.0,), p)
    y1 = blk.output(0, z, (1.5,), p)
    assert y0 == pytest.approx(0.1 * 1.0 / 0.01) and y1 == pytest.approx(0.1 * 0.5 / 0.01)


# --- parameter checks --------------------------------------------------------------------------------

def test_kd_without_n_asks_for_a_filter_with_a_value():
    found = diagnostics(loop(f"{{type: pid, kp: {KP}, ki: {KI}, kd: {KD}}}", stop=1.0))
    assert [dg.code for dg in found] == ["E107"]
    assert "pure derivative" in found[0].what and "n: 2.98e+04" in found[0].fix


def test_pid_parameter_combinations_are_checked():
    def names(**raw):
        return [n for n, _ in problems("pid", **raw)]

    assert names(kp=1, lower=2.0, upper=1.0) == ["lower"]
    assert names(kp=1, upper=1.0, anti_windup="back_calculation") == ["kb"]
    assert names(kp=1, kb=2.0) == ["kb"]
    assert names(kp=1, b=0.5) == ["b"]
    assert names(kp=1, offset=0.1) == ["offset"]
    assert names(kp=1, anti_windup="clamp")[0] == "anti_windup"
    assert names(kp=1, sample_time=0) == ["sample_time"]
    assert names(kd=0.1, sample_time=0.01) == []


# --- lead-lag ---------------------------------------------------------------------------------------

PAPER_COMPENSATOR = dict(kc=11.0, lead_zero=-180.0, lead_pole=-750.0, lag_zero=-0.001, lag_pole=-0.0001)


def test_lead_lag_forms_agree_and_equal_the_paper_compensator():
    import control
    tau = dict(kc=11.0, tau_lead=1 / 180, alpha=180 / 750, tau_lag=1000.0, beta=10.0)  # exactly eq. 15
    text = lambda d: "{type: lead_lag, " + ", ".join(f"{k}: {v!r}" for k, v in d.items()) + "}"  # noqa: E731
    r = run(diagram(f"""
        u: {{type: step}}
        zp: {text(PAPER_COMPENSATOR)}
        tc: {text(tau)}
    """, "- u -> zp\n- u -> tc", stop=0.05, output_step=1e-4, **TIGHT))
    s = control.tf("s")
    paper = 11 * (s + 180) / (s + 750) * (s + 0.001) / (s + 0.0001)
    ref = control.step_response(paper, T=r.t).outputs
    np.testing.assert_allclose(r["zp.y"], ref, rtol=0, atol=11 * SOLVER_TOL)
    np.testing.assert_allclose(r["tc.y"], r["zp.y"], rtol=0, atol=11 * SOLVER_TOL)
    assert r["zp.y"][0] == pytest.approx(11.0)  # biproper: the high-frequency gain at once


def test_lead_lag_printed_time_constants_round_to_the_printed_compensator():
    printed = make("lead_lag", kc=11.0, tau_lead=0.00556, alpha=0.24, tau_lag=1000.0, beta=10.0)
    exact = make("lead_lag", **PAPER_COMPENSATOR)
    for s in (0.001j, 1j, 300j, 1e4j):
        h = [(lambda A, B, C, D: (C @ np.linalg.solve(s * np.eye(2) - A, B) + D)[0, 0])(*b.block.linearize(b.params))
             for b in (printed, exact)]
        np.testing.assert_allclose(h[0], h[1], rtol=3e-3)  # 179.9 vs 180, 749.4 vs 750 rad/s
        np.testing.assert_allclose(h[1], 11 * (s + 180) / (s + 750) * (s + 0.001) / (s + 0.0001), rtol=1e-10)


def test_lead_only_and_the_lead_lag_loop_match_python_control():
    import control
    s = control.tf("s")
    r = run(loop("{type: lead_lag, kc: 11, lead_zero: -180, lead_pole: -750, lag_zero: -0.001, lag_pole: -0.0001}",
                 stop=0.3, output_step=1e-4, **TIGHT))
    paper = 11 * (s + 180) / (s + 750) * (s + 0.001) / (s + 0.0001)
    ref = control.step_response(control.feedback(paper * control.tf(PLANT_NUM, PLANT_DEN), 1), T=r.t)
    np.testing.assert_allclose(r["beam.y"], ref.outputs, rtol=0, atol=SOLVER_TOL)
    lead = make("lead_lag", kc=2.0, tau_lead=0.1, alpha=0.2)
    assert lead.n_states == 1 and lead.feedthrough
    A, B, C, D = lead.block.linearize(lead.params)
    np.testing.assert_allclose((C @ np.linalg.solve(3j * np.eye(1) - A, B) + D)[0, 0], 2 * (3j + 10) / (3j + 50),
                               rtol=1e-12)


def test_lead_lag_forms_are_complete_and_never_mixed():
    def first(**raw):
        found = problems("lead_lag", **raw)
        return (found[0][0], found[0][1]) if found else None

    assert first(kc=1, tau_lead=0.1, alpha=0.5, lag_zero=-1, lag_pole=-0.1)[1].startswith("mixes the two forms")
    assert first(kc=1, tau_lead=0.1) == ("alpha", "'tau_lead' is given without 'alpha' / add 'alpha' "
                                                  "(or remove 'tau_lead')")
    assert first(kc=1, lead_zero=-1, lead_pole=-5, lag_pole=-0.1)[0] == "lag_zero"
    assert first(kc=1, lag_zero=-1, lag_pole=-0.1)[1].startswith("the lead part")
    assert first(kc=1)[1].startswith("no compensator given")
    assert first(kc=1, tau_lead=0.1, alpha=0.0)[0] == "alpha"  # must be > 0
    assert [dg.code for dg in diagnostics(diagram("""
        u: {type: step}
        c: {type: lead_lag, kc: 1, tau_lead: 0.1, alpha: 0.3, lead_pole: -5}
    """, "- u -> c", stop=1.0))] == ["E107"]
