"""The seed paper's simulated figures: what gflow reproduces, under which assumption, and what not.

Expected values come from python-control, scipy or the paper's own data on the same loops
(dense explicit time grids), never from gflow's own output. Where the paper's printed figure
is reproduced, the test says under which definition; where it cannot be, the test pins what
the paper's own equations give instead. The tests named `test_the_..._of_the_doc` read each
figure docs/paper.md quotes out of its text and recompute it, to the digits it shows.
"""

from __future__ import annotations

import functools
import os

import control
import numpy as np
import pytest

import gflow
from doc_sessions import agrees, figures
from gflow.metrics import step_metrics

ROOT = os.path.join(os.path.dirname(__file__), "..", "diagrams")
PLANT = ([337.5], [1.0, 8.1, 5994.0])
KP, KI, KD, N = 6.55, 149.36, 0.022, 1.0e4
DENSE = np.linspace(0.0, 2.0, 200_001)  # 10 us
LEADLAG_T = DENSE[::10]  # 100 us: its figures are shown to 3 or 4 digits


def path(name):
    return os.path.join(ROOT, name)


def plant():
    return control.tf(*PLANT)


def pid_filtered():
    # kp + ki/s + kd n s/(s + n): the derivative filter the diagrams use
    return control.tf([KP], [1]) + control.tf([KI], [1, 0]) + control.tf([KD * N, 0], [1, N])


def leadlag():
    return 11 * control.tf([1, 180], [1, 750]) * control.tf([1, 0.001], [1, 0.0001])


@functools.lru_cache(maxsize=None)
def pid_unlimited_run():
    """maglev_pid_unlimited.yaml as written, run once for every test that reads it."""
    return gflow.load(path("maglev_pid_unlimited.yaml")).run()


@functools.lru_cache(maxsize=None)
def dense_step(which):
    """The step response on DENSE of one of the paper's linear loops. The PID loops' by partial
    fractions, y(t) = sum r_i e^(p_i t) over the poles of T(s)/s (distinct and well apart: equal
    to python-control's step_response to 1e-12, 25 times faster); the lead-lag loop's, whose
    pole at -2.2e-4 nearly cancels its lag zero, by python-control on LEADLAG_T (exact at each
    sample: a step is held between them)."""
    if which == "leadlag":
        _, y = control.step_response(control.feedback(leadlag_tau_form() * plant(), 1), T=LEADLAG_T)
        return np.asarray(y)
    from scipy.signal import residue
    loop = pure_derivative_loop() if which == "pure" else control.feedback(pid_filtered() * plant(), 1)
    r, p, _ = residue(loop.num[0][0], np.polymul(loop.den[0][0], [1, 0]))
    return np.real(np.exp(np.outer(DENSE, p)) @ r)


def test_partial_fractions_give_python_controls_step_response():
    for which, loop in (("pure", pure_derivative_loop()), ("filtered", control.feedback(pid_filtered() * plant(), 1))):
        _, y = control.step_response(loop, T=DENSE[::100])
        assert np.max(np.abs(dense_step(which)[::100] - y)) < 1e-9


def test_plant_poles_are_the_printed_ones():
    poles = np.sort_complex(control.poles(plant()))
    assert poles[0] == pytest.approx(complex(-4.05, -np.sqrt(5994 - 4.05 ** 2)), rel=1e-9)
    assert abs(poles[1].imag) == pytest.approx(77.31, abs=0.005)  # printed 77.31 (truncated 77.3149)


def test_pid_linear_loop_matches_python_control():
    r = pid_unlimited_run()
    loop = control.feedback(pid_filtered() * plant(), 1)
    _, y = control.step_response(loop, T=r.t)
    assert np.max(np.abs(r["beam.y"] - y)) < 1e-6


@pytest.mark.parametrize("band", [0.01, 0.02])
def test_pid_metrics_equal_python_controls_loop(band):
    r = pid_unlimited_run()
    got = step_metrics(r.t, r["beam.y"], final=1.0, band=band)
    want = step_metrics(DENSE, dense_step("filtered"), final=1.0, band=band)  # python-control's, see dense_step
    assert got.settling_time == pytest.approx(want.settling_time, abs=1e-3)
    assert got.overshoot == pytest.approx(want.overshoot, abs=1e-3)


def test_pid_figures_of_the_paper_are_reproduced_with_a_one_percent_band():
    """Ts = 0.776578 s, Mp = 0.116312 % (paper, Table 1): reproduced by the linear loop only
    with a 1 % settling band; LabVIEW's default 2 % band gives 0.697 s."""
    r = pid_unlimited_run()
    m1 = step_metrics(r.t, r["beam.y"], final=1.0, band=0.01)
    m2 = step_metrics(r.t, r["beam.y"], final=1.0, band=0.02)
    assert m1.settling_time == pytest.approx(0.776578, abs=1e-3)
    assert m1.overshoot == pytest.approx(0.116312, abs=2e-3)
    assert abs(m2.settling_time - 0.776578) > 0.05
    assert abs(r["beam.y"][-1] - 1.0) < 1e-3  # ess = 0: the integrator


def test_pid_loop_with_the_12_volt_limit_saturates_and_cannot_settle_at_one():
    """The same PID with +-12 V and a unit step: holding y = 1 needs 5994/337.5 = 17.76 V."""
    r = gflow.load(path("maglev_pid.yaml")).run()
    assert np.max(np.abs(r["sat.y"])) == pytest.approx(12.0)
    ceiling = 12.0 * 337.5 / 5994.0
    assert r["beam.y"][-1] == pytest.approx(ceiling, abs=1e-3)
    m = step_metrics(r.t, r["beam.y"], reference=r["ref.y"], band=0.02)
    assert m.steady_state_error == pytest.approx(1 - ceiling, abs=1e-3)


def test_leadlag_as_printed_is_far_from_its_designed_poles():
    loop = control.feedback(leadlag() * plant(), 1)
    poles = control.poles(loop)
    assert not np.any(np.abs(poles - complex(-200, 450)) < 50)
    # the magnitude condition at -200+450j asks for a gain about 100 times the printed 11
    s = complex(-200, 450)
    L = control.evalfr(leadlag() * plant(), s) / 11
    assert 1 / abs(L) == pytest.approx(1107, rel=0.01)


def test_leadlag_loop_matches_python_control_and_not_the_papers_figures():
    r = gflow.load(path("maglev_leadlag_unlimited.yaml")).run()
    tau_form = 11 * control.tf([1, 1 / 0.00556], [1, 1 / (0.24 * 0.00556)]) * \
        control.tf([1, 1 / 1000], [1, 1 / 10000])
    _, y = control.step_response(control.feedback(tau_form * plant(), 1), T=r.t)
    assert np.max(np.abs(r["beam.y"] - y)) < 1e-6
    dc = control.dcgain(control.feedback(leadlag() * plant(), 1))
    assert 1 - dc == pytest.approx(0.402, abs=1e-3)  # type 0: ess 0.40, not the printed 0.0025
    m = step_metrics(r.t, r["beam.y"], reference=1.0, band=0.02)
    assert m.peak == pytest.approx(np.max(y), abs=1e-4)
    assert np.max(r["beam.y"]) < 1.0  # never reaches the reference: no 37.6 % overshoot of it
    assert abs(m.steady_state_error - 0.0025) > 0.5


def test_leadlag_with_the_limit_stays_linear():
    r = gflow.load(path("maglev_leadlag.yaml")).run()
    assert np.max(np.abs(r["ctrl.y"])) == pytest.approx(11.0, abs=1e-3)  # kc * 1 at t = 0+: below 12 V
    assert np.max(np.abs(r["ctrl.y"] - r["sat.y"])) == 0.0


def test_euler_at_ten_milliseconds_diverges_on_the_pid_loop():
    """The paper's solver remark: explicit Euler at 10 ms. It does not oscillate: it diverges
    (|1 + h lambda| = 1.31 per step for the loop's 90 rad/s pair) and the run stops on Inf."""
    loop = control.feedback(control.tf([KD, KP, KI], [1, 0]) * plant(), 1)
    assert np.max(np.abs(1 + 0.01 * control.poles(loop))) > 1.3
    r = gflow.load(path("maglev_pid_unlimited.yaml"), settings=dict(solver="euler", step=0.01,
                                                                  output_step=0.01)).run()
    assert r.error is not None and r.error.code == "E310"
    assert len(r.t) > 10  # what was logged before is kept


@pytest.mark.parametrize("diagram", ["maglev_pid_unlimited.yaml", "maglev_leadlag_unlimited.yaml"])
def test_rk23_with_the_papers_step_range_is_unstable_and_says_so(diagram):
    """RK23 with steps held in 10..100 ms (tolerance 0.1): every step is forced at min_step
    and counted; the lead-lag's -746 rad/s pole needs h < 3.4 ms, the PID loop's filter too."""
    r = gflow.load(path(diagram), settings=dict(solver="rk23", step=0.01, min_step=0.01, max_step=0.1,
                                                rtol=0.1, atol=0.1, output_step=0.01)).run()
    assert r.stats.forced_at_min_step > 0
    assert r.error is not None and r.error.code == "E310"


# The figures docs/paper.md quotes, read out of its text (doc_sessions.figures) and recomputed,
# so that the page and the tests cannot disagree. Console blocks are checked by test_doc_figures.py.

PAPER_MD = open(os.path.join(ROOT, "..", "docs", "paper.md"), encoding="utf-8").read()


def quoted(pattern):
    return figures(PAPER_MD, pattern)


def pure_derivative_loop():
    return control.feedback(control.tf([KD, KP, KI], [1, 0]) * plant(), 1)


def test_the_pid_table_of_the_doc():
    r = pid_unlimited_run()
    y = dense_step("pure")
    for band, row in ((0.01, r"\| settling time \| 0.776578 s \| NUM s \| NUM s \| 1 % \|"),
                      (0.02, r"\| settling time \| \| NUM s \| NUM s \| 2 % \|")):
        ours, ideal = quoted(row)
        assert agrees(ours, step_metrics(r.t, r["beam.y"], band=band).settling_time)  # y_final: y(2 s)
        assert agrees(ideal, step_metrics(DENSE, y, final=1.0, band=band).settling_time)
    ours, ideal = quoted(r"\| overshoot \| 0.116312 % \| NUM % \| NUM % \|")
    assert agrees(ours, step_metrics(r.t, r["beam.y"], band=0.02).overshoot)
    assert agrees(ideal, step_metrics(DENSE, y, final=1.0).overshoot)
    ours, ideal = quoted(r"\| steady-state error \| 0 \| NUM \| NUM \|")
    assert agrees(ours, abs(1 - r["beam.y"][-1]))
    assert agrees(ideal, abs(1 - control.dcgain(pure_derivative_loop())))


def settling_time(y, band):
    """The last time |y - 1| leaves the band, interpolated between the samples of DENSE."""
    out = np.nonzero(np.abs(y - 1.0) > band)[0][-1]
    e0, e1 = abs(y[out] - 1.0), abs(y[out + 1] - 1.0)
    return DENSE[out] + (DENSE[out + 1] - DENSE[out]) * (e0 - band) / (e0 - e1)


def test_the_band_that_gives_the_printed_settling_time():
    from scipy.optimize import brentq
    ideal, filtered, gap = quoted(r"0.776578 s exactly is NUM % on the pure-derivative loop \(NUM % "
                                  r"with n = 1e4\); the printed digits are within NUM ms")
    for shown, which in ((ideal, "pure"), (filtered, "filtered")):
        y = dense_step(which)
        band = brentq(lambda b: settling_time(y, b) - 0.776578, 0.0095, 0.0105, xtol=1e-8)
        assert agrees(shown, 100 * band)
    y = dense_step("pure")
    assert agrees(gap, 1e3 * abs(step_metrics(DENSE, y, final=1.0, band=0.01).settling_time - 0.776578))
    two, = quoted(r"the 2 % band, LabVIEW's usual default, gives NUM s")
    assert agrees(two, step_metrics(DENSE, y, final=1.0, band=0.02).settling_time)


def clipped_loop_overshoot(a):
    """The PID of maglev_pid.yaml (n = 1e4) behind the +-12 V limit, by solve_ivp: the overshoot in %
    of y(2 s) and of the step a."""
    from scipy.integrate import solve_ivp

    def f(t, x):
        y, v, xi, xf = x
        e = a - y
        u = min(12.0, max(-12.0, KP * e + KI * xi + KD * N * (e - xf)))
        return [v, 337.5 * u - 8.1 * v - 5994.0 * y, e, N * (e - xf)]
    s = solve_ivp(f, (0, 2), [0, 0, 0, 0], method="LSODA", rtol=1e-10, atol=1e-12, max_step=1e-3,
                  dense_output=True)
    y = s.sol(np.linspace(0.5, 2.0, 150_001))[0]
    return 100 * (y.max() - y[-1]) / y[-1], 100 * (y.max() - a) / a


def test_the_clipped_kick_overshoot_range():
    kick, clip, low, high = quoted(r"kick, NUM V per unit of step with n = 1e4, is clipped for every "
                                   r"step above NUM and the overshoot grows from the linear loop's NUM % to NUM %")
    top, = quoted(r"steps small enough not to saturate in steady state \(up to NUM\)")
    assert agrees(kick, KD * N) and agrees(clip, 12.0 / (KD * N))
    assert float(top) < 12.0 * 337.5 / 5994.0  # no steady-state saturation up to there
    assert agrees(low, step_metrics(DENSE, dense_step("filtered")).overshoot)
    assert agrees(high, clipped_loop_overshoot(float(top))[0])
    of_step = quoted(r"\(of y at 2 s, as `gflow metrics` measures it; NUM % to NUM % of the step\)")
    assert agrees(of_step[0], step_metrics(DENSE, dense_step("filtered"), final=1.0).overshoot)
    assert agrees(of_step[1], clipped_loop_overshoot(float(top))[1])


def test_the_pole_figures_of_the_doc():
    re_, im, real = quoted(r"With the pure derivative \(python-control\) they are NUM \+- NUMj and NUM")
    poles = control.poles(pure_derivative_loop())
    pair = poles[np.argmax(poles.imag)]
    assert agrees(re_, pair.real) and agrees(im, pair.imag)
    assert agrees(real, poles[np.argmin(np.abs(poles.imag) + 1e9 * (poles.imag != 0))].real)
    tau_pair, tau_real = quoted(r"tau NUM s, than the real pole, NUM s")
    filtered = control.poles(control.feedback(pid_filtered() * plant(), 1))
    fast, = quoted(r"the derivative filter's pole at NUM besides")
    assert agrees(fast, min(filtered.real))
    assert agrees(tau_pair, -1 / filtered[np.argmax(filtered.imag)].real)
    assert agrees(tau_real, -1 / max(p.real for p in filtered if p.imag == 0))


def test_the_limit_figures_of_the_doc():
    volts, limit, t_pinned, ceiling, metres = quoted(
        r"u = 5994/337.5 y = NUM y volts, so the limit binds in steady state for any step above "
        r"12/17.76 = NUM .* sits at \+12 V from NUM s on and the beam settles at 12 x 337.5/5994 = NUM, "
        r".* deflect the beam by NUM m")
    assert agrees(volts, 5994 / 337.5) and agrees(limit, 12 * 337.5 / 5994)
    r = gflow.load(path("maglev_pid.yaml")).run()
    off = np.nonzero(np.abs(r["sat.y"] - 12.0) > 1e-9)[0]
    assert agrees(t_pinned, r.t[off[-1] + 1])
    assert agrees(ceiling, 12 * 337.5 / 5994) and abs(r["beam.y"][-1] - float(ceiling)) < 2e-4
    assert agrees(metres, 12 * 337.5 / 5994)


def leadlag_tau_form(kc=11.0):
    return kc * control.tf([1, 1 / 0.00556], [1, 1 / (0.24 * 0.00556)]) * control.tf([1, 1e-3], [1, 1e-4])


def test_the_leadlag_table_of_the_doc():
    y = dense_step("leadlag")
    m = step_metrics(LEADLAG_T, y, band=0.02)
    ts, = quoted(r"\| settling time \| 0.025 s \| NUM s \(2 % of y\(2 s\)\) \|")
    os_, y2, peak = quoted(r"\| overshoot \| 37.576 % \| NUM % of y\(2 s\) = NUM; the reference is never "
                           r"reached \(peak NUM\) \|")
    e2, einf, t0 = quoted(r"\| steady-state error \| 0.0025 \| NUM at 2 s; NUM at t -> infinity "
                          r"\(1 - T\(0\), T\(0\) = NUM\) \|")
    dc = control.dcgain(control.feedback(leadlag() * plant(), 1))
    assert agrees(ts, m.settling_time) and agrees(os_, m.overshoot)
    assert agrees(y2, y[-1]) and agrees(peak, y.max()) and y.max() < 1.0
    assert agrees(e2, 1 - y[-1]) and agrees(einf, 1 - dc) and agrees(t0, dc)


def test_the_leadlag_poles_of_the_doc():
    fast, re_, im, slow, re_p, im_p = quoted(r"With kc = 11 the closed-loop poles are NUM, \*\*NUM \+- NUMj\*\* and "
                                             r"NUM: the complex pair has barely moved from the plant's NUM \+- NUMj")
    p = control.poles(control.feedback(leadlag() * plant(), 1))
    pair = p[np.argmax(p.imag)]
    assert agrees(fast, min(p.real)) and agrees(slow, max(p.real))
    assert agrees(re_, pair.real) and agrees(im, pair.imag)
    q = control.poles(plant())
    assert agrees(re_p, q[0].real) and agrees(im_p, abs(q[0].imag))
    angle, kc, times, kc_design, zero, pole = quoted(
        r"the compensator-plant angle is NUM deg .* asks for \*\*kc = NUM\*\*, NUM times the printed 11. .* "
        r"puts kc about NUM with the zero at NUM and the pole at NUM")
    s = complex(-200, 450)
    L = control.evalfr(leadlag() * plant(), s)
    assert agrees(angle, np.degrees(np.angle(L))) and agrees(kc, 11 / abs(L)) and agrees(times, 1 / abs(L))
    # Ogata's lead with the zero at -180: the pole from the angle condition, kc from the magnitude one
    phi = np.pi - np.angle(control.evalfr(plant(), s))
    theta_pole = np.angle(s + 180) - phi
    p_c = s.real - s.imag / np.tan(theta_pole)
    kc_lead = 1 / abs((s + 180) / (s - p_c) * control.evalfr(plant(), s))
    assert abs(kc_lead - float(kc_design)) < 5 and agrees(zero, -180) and agrees(pole, p_c)


def test_the_leadlag_reasons_of_the_doc():
    lag, gain, settles, final = quoted(r"the lag is 1 and the loop gain 11 x NUM x 337.5/5994 = NUM, so y settles "
                                       r"near NUM. The loop is type 0 \(no integrator\): its final error is NUM")
    assert agrees(lag, 180 / 750) and agrees(gain, 11 * 180 / 750 * 337.5 / 5994)
    assert agrees(settles, dense_step("leadlag")[-1])
    assert agrees(final, 1 / (1 + 11 * 180 / 750 * 10 * 337.5 / 5994))
    kc_mp, kc_ess = quoted(r"37.6 % overshoot of the reference needs kc about NUM, an error of 0.0025 needs "
                           r"kc about NUM")
    t = np.linspace(0.0, 0.3, 30_001)

    def overshoot(kc):
        _, y = control.step_response(control.feedback(leadlag() / 11 * kc * plant(), 1), T=t)
        return 100 * (y.max() - 1)
    assert overshoot(float(kc_mp) - 10) < 37.576 < overshoot(float(kc_mp) + 10)
    k0 = 180 / 750 * 10 * 337.5 / 5994  # the loop's DC gain per unit of kc
    assert abs((1 / 0.0025 - 1) / k0 - float(kc_ess)) < 10
    zeta, mp, ts_ms, re2, im2 = quoted(r"-200 \+- 450j has zeta = NUM \(overshoot NUM %, .* settles in NUM ms "
                                       r"\(2 %\), not 10 ms; 25 % in 10 ms would need NUM \+- NUMj")
    z = 200 / abs(complex(-200, 450))
    assert agrees(zeta, z) and agrees(mp, 100 * np.exp(-np.pi * z / np.sqrt(1 - z * z)))
    assert agrees(ts_ms, 1e3 * 4 / 200)
    z25 = -np.log(0.25) / np.hypot(np.pi, np.log(0.25))
    assert agrees(re2, -4 / 0.01) and agrees(im2, 400 * np.sqrt(1 - z25 ** 2) / z25)


def test_the_model_constants_of_the_doc():
    """The paper's data: m 0.0075 kg, m_c 0.02 kg, b 0.1 N s/m, E 195 GPa, W 16 mm, t 0.7 mm, L 150 mm."""
    m, m_c, b, E, W, t, L = 0.0075, 0.02, 0.1, 195e9, 0.016, 0.0007, 0.150
    meq, meq_tf = quoted(r"\| M_eq = m \+ 0.25 m_c \| 0.0123 kg \| NUM kg \| 1/81 = NUM kg \|")
    keq, = quoted(r"\| k_eq = 3EI/L\^3 \| 74 N/m \| NUM N/m \(E 195 GPa")
    inv, kv = quoted(r"1/\(K_v M_eq\) = NUM \| F = K_v V, K_v = 50 N/12 V = NUM \|")
    re_data, im_data, re_tf, im_tf = quoted(r"\| poles \| -4.05 \+- 77.31j \| NUM \+- NUMj \| NUM \+- NUMj \|")
    narrow, = quoted(r"a 15 mm wide ruler would give NUM")
    inv81, formula, k_again = quoted(r"gives M_eq = 1/NUM kg. They are not consistent with the printed formula "
                                     r"m \+ 0.25 m_c \(NUM\). - k_eq = 74 N/m does not follow from the stated beam: "
                                     r"3EI/L\^3 = NUM N/m")
    assert agrees(inv81, 8.1 / 0.1) and agrees(formula, m + 0.25 * m_c)
    k = 3 * E * (W * t ** 3 / 12) / L ** 3
    assert agrees(meq, m + 0.25 * m_c) and agrees(meq_tf, 1 / 81)
    assert 0.1 / 8.1 == pytest.approx(1 / 81) and 337.5 / 81 == pytest.approx(50 / 12)  # one M_eq for all three
    assert agrees(keq, k) and agrees(k_again, k) and agrees(narrow, k * 15 / 16) and agrees("74", 5994 / 81)
    assert agrees(inv, 1 / (50 / 12 / 81)) and agrees(kv, 50 / 12)
    pd = np.roots([m + 0.25 * m_c, b, k])
    assert agrees(re_data, pd[0].real) and agrees(im_data, abs(pd[0].imag))
    pt = np.roots(PLANT[1])
    assert agrees(re_tf, pt[0].real) and agrees(im_tf, abs(pt[0].imag))


def rk23_stability_limit(poles):
    """The largest h for which |R(h lambda)| <= 1 for every pole, R(z) = 1 + z + z^2/2 + z^3/6."""
    from scipy.optimize import brentq
    growth = lambda h: max(abs(1 + z + z ** 2 / 2 + z ** 3 / 6) for z in h * np.asarray(poles)) - 1
    hs = np.geomspace(1e-6, 1.0, 2000)
    first = next(i for i, h in enumerate(hs) if growth(h) > 0)
    return brentq(growth, hs[first - 1], hs[first], xtol=1e-9)


def test_the_solver_figures_of_the_doc():
    loop, plant_only, h_euler, hn = quoted(r"\|1 \+ h lambda\| = NUM per step for the loop's 90 rad/s pair "
                                           r"\(the plant alone: NUM\), stable only below h = NUM ms.* h n = NUM\)")
    p = control.poles(pure_derivative_loop())
    pair = p[np.argmax(p.imag)]
    assert agrees(loop, np.max(np.abs(1 + 0.01 * p)))
    assert agrees(plant_only, np.max(np.abs(1 + 0.01 * control.poles(plant()))))
    assert agrees(h_euler, 1e3 * -2 * pair.real / abs(pair) ** 2) and agrees(hn, 0.01 * N)
    pure, filt, ll = quoted(r"stable for the pure-derivative PID loop only below h = NUM ms \(the diagram's, "
                            r"with its derivative filter at -9992.56, only below NUM ms\) and for the lead-lag "
                            r"loop \(its -746 rad/s pole\) only below NUM ms")
    assert agrees(pure, 1e3 * rk23_stability_limit(p))
    assert agrees(filt, 1e3 * rk23_stability_limit(control.poles(control.feedback(pid_filtered() * plant(), 1))))
    assert agrees(ll, 1e3 * rk23_stability_limit(control.poles(control.feedback(leadlag() * plant(), 1))))


def sampled_pid_poles(T):
    """The PID of maglev_pid_rig.yaml sampled at T (backward Euler integral and derivative) on the
    plant discretised with a zero-order hold: kp + ki T z/(z - 1) + kd (z - 1)/(T z)."""
    z = control.tf([1, 0], [1], T)
    c = KP + KI * T * z / (z - 1) + KD * (z - 1) / (T * z)
    return control.poles(control.feedback(c * control.c2d(plant(), T, "zoh"), 1))


def test_the_sampled_pid_figures_of_the_doc():
    from scipy.optimize import brentq
    largest, limit_ms = quoted(r"largest \|z\| = NUM, the pair above; stable only below NUM ms sampling")
    assert agrees(largest, np.max(np.abs(sampled_pid_poles(0.01))))
    limit = brentq(lambda T: np.max(np.abs(sampled_pid_poles(T))) - 1, 0.005, 0.01, xtol=1e-9)
    assert agrees(limit_ms, 1e3 * limit)
    r = gflow.load(path("maglev_pid_unlimited.yaml"), set={"pid.sample_time": 0.01, "pid.n": None},
                   settings=dict(stop=1.0)).run()
    y = r["beam.y"]  # the sampled loop as simulated grows as the largest |z| says
    assert np.max(np.abs(y[r.t > 0.5] - 1)) > np.max(np.abs(y[(r.t > 0.2) & (r.t < 0.5)] - 1))


def test_the_link_figures_of_the_doc():
    import importlib.util
    from gflow.hardware import linx
    spec = importlib.util.spec_from_file_location("bench_link", os.path.join(ROOT, "..", "benchmarks", "bench_link.py"))
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    n_plain, wire_ms, plain_hz, custom_hz, n_custom = quoted(
        r"two pins, NUM bytes\) takes NUM ms on the wire: .* \(NUM Hz at best .* NUM Hz with gflow's combined "
        r"command, NUM bytes")
    wire, limit, n = bench.cycle_limit_s(9600, 1e-3, custom=False)
    assert agrees(n_plain, n) and agrees(wire_ms, 1e3 * linx.wire_time_s(n, 9600)) and agrees(plain_hz, 1 / limit)
    _, limit, n = bench.cycle_limit_s(9600, 1e-3, custom=True)
    assert agrees(n_custom, n) and agrees(custom_hz, 1 / limit)
    margins, = quoted(r"9600 baud alone is 36.5 ms, NUM delay margins")
    loop = pid_filtered() * plant()
    _, pm, _, wg = control.margin(loop)
    assert agrees(margins, wire / (np.radians(pm) / wg))


def test_the_rig_figures_of_the_doc():
    from gflow.blocks.sensors import PAPER_DISPLACEMENT_MM as X, PAPER_VOLTS as V
    counts, lsb, lsb8 = quoted(r"is NUM counts of the Nano's 10-bit ADC \(NUM mV a count\); it matches an "
                               r"8-bit scale \(NUM mV\)")
    assert agrees(counts, 0.02 / (5 / 1024)) and agrees(lsb, 5000 / 1024) and agrees(lsb8, 5000 / 255)
    lo, hi, lo2, hi2 = quoted(r"0.02 V is NUM-NUM um between 0.25 and 1 mm, but NUM-NUM um above 1.75 mm")
    um = 1e3 * 0.02 / (np.diff(V) / np.diff(X))
    x0 = np.asarray(X[:-1])
    assert agrees(lo, um[(x0 >= 0.25) & (x0 < 1)].min()) and agrees(hi, um[(x0 >= 0.25) & (x0 < 1)].max())
    assert agrees(lo2, um[x0 >= 1.75].min()) and agrees(hi2, um[x0 >= 1.75].max())
    ess, mp = quoted(r"contradicts the model's NUM; its 90 % overshoot is close to the kc = 11 model's overshoot "
                     r"of its own short-window final value \(NUM %\)")
    loop = control.feedback(leadlag_tau_form() * plant(), 1)
    assert agrees(ess, 1 - control.dcgain(loop)) and agrees(mp, step_metrics(LEADLAG_T, dense_step("leadlag")).overshoot)
    times, = quoted(r"0.15 s on the rig against 0.025 s simulated is NUM times")
    assert agrees(times, 0.15 / 0.025)


def test_the_delay_figures_of_the_doc():
    pm, w, dm = quoted(r"a phase margin of NUM deg at NUM rad/s is a \*\*delay margin of NUM ms\*\*")
    _, phase_margin, _, wg = control.margin(pid_filtered() * plant())
    assert agrees(pm, phase_margin) and agrees(w, wg) and agrees(dm, 1e3 * np.radians(phase_margin) / wg)
    ms, hz, unstable_ms = quoted(r"at NUM ms the loop rings at NUM Hz \(the overshoot and settling time above\), "
                                 r"at NUM ms")
    model = gflow.load(path("maglev_pid_delay.yaml"))
    assert agrees(ms, 1e3 * model.diagram.blocks["link"].params["delay"].value) and agrees(hz, wg / (2 * np.pi))
    assert float(ms) < float(dm) < float(unstable_ms)
