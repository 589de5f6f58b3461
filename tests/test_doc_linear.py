"""The figures docs/linear.md derives from the commands it shows, read out of its text and
recomputed with python-control (the commands' own output is checked by test_doc_figures.py)."""

from __future__ import annotations

import os

import numpy as np
import pytest

from doc_sessions import agrees, figures
from gflow.metrics import step_metrics

control = pytest.importorskip("control")

ROOT = os.path.join(os.path.dirname(__file__), "..")
LINEAR_MD = open(os.path.join(ROOT, "docs", "linear.md"), encoding="utf-8").read()
G = ([337.5], [1.0, 8.1, 5994.0])
KP, KI, KD, N = 6.55, 149.36, 0.022, 1.0e4


def quoted(pattern):
    return figures(LINEAR_MD, pattern)


def plant():
    return control.tf(*G)


def pid(kp=KP, ki=KI, kd=KD):
    return control.tf([kp], [1]) + control.tf([ki], [1, 0]) + control.tf([kd * N, 0], [1, N])


def leadlag(kc=11.0):
    return kc * control.tf([1, 180], [1, 750]) * control.tf([1, 0.001], [1, 0.0001])


def test_the_plant_figures():
    re_, im, zeta, wn = quoted(r"\*\*The plant\*\*: poles NUM ± NUMj \(damping NUM, wn NUM rad/s\)")
    p = control.poles(plant())
    p = p[np.argmax(p.imag)]
    assert agrees(re_, p.real) and agrees(im, p.imag)
    assert agrees(zeta, -p.real / abs(p)) and agrees(wn, abs(p))


def test_the_pid_loop_figures():
    zeta, pm, tau, hz = quoted(r"a lightly damped pair \(damping NUM\) .* a phase margin of NUM° .* "
                               r"a dominant real pole \(time constant NUM s\) and a lightly damped NUM Hz pair")
    loop = control.feedback(pid() * plant(), 1)
    p = control.poles(loop)
    pair = p[np.argmax(p.imag)]
    assert agrees(zeta, -pair.real / abs(pair)) and agrees(hz, pair.imag / (2 * np.pi))
    assert agrees(tau, -1 / max(q.real for q in p if q.imag == 0))
    _, phase_margin, _, _ = control.margin(pid() * plant())
    assert agrees(pm, phase_margin)


def test_the_reference_amplitude_figures():
    dc, volts, beam = quoted(r"The plant's DC gain is 337.5/5994 = NUM, so holding the beam at 1 needs NUM V, "
                             r".* the actuator pinned at 12 V and the beam at NUM")
    assert agrees(dc, 337.5 / 5994) and agrees(volts, 5994 / 337.5) and agrees(beam, 12 * 337.5 / 5994)


def test_the_tuning_figures():
    """The tuned gains the doc's (slow) tune session prints, linearized with python-control."""
    kp, ki, kd = (float(v) for v in quoted(r"--set pid.kp=NUM --set pid.ki=NUM --set pid.kd=NUM"))
    zeta, pm, wc = quoted(r"a pair of damping NUM besides the filter's, with a phase margin of NUM° at NUM rad/s")
    p = control.poles(control.feedback(pid(kp, ki, kd) * plant(), 1))
    pair = p[np.argmax(p.imag)]
    assert agrees(zeta, -pair.real / abs(pair))
    _, phase_margin, _, w_pm = control.margin(pid(kp, ki, kd) * plant())
    assert agrees(pm, phase_margin) and agrees(wc, w_pm)
    volts, = quoted(r"the 0.5 mm step asks NUM V of the proportional term alone")
    assert agrees(volts, kp * 0.5)


def test_the_leadlag_figures():
    lead, lag, short, factor = quoted(r"The paper's zero and pole add NUM° at s_d \(its lag NUM°\), NUM° short of "
                                      r"the angle condition; with kc = 11 .* by a factor of NUM")
    s = complex(-200, 450)
    lead_deg = np.degrees(np.angle((s + 180) / (s + 750)))
    lag_deg = np.degrees(np.angle((s + 0.001) / (s + 0.0001)))
    total = np.degrees(np.angle(control.evalfr(leadlag() * plant(), s)))
    assert agrees(lead, lead_deg) and agrees(lag, lag_deg) and agrees(short, 180 - abs(total))
    assert agrees(factor, 1 / abs(control.evalfr(leadlag() * plant(), s)))
    reach, = quoted(r"reaches only NUM in 2 s")
    t = np.linspace(0, 2, 20_001)  # a step is held between samples: the response is exact at each
    _, y = control.step_response(control.feedback(leadlag() * plant(), 1), T=t)
    assert agrees(reach, y[-1])
    t = np.linspace(0, 0.2, 20_001)  # settled long before 0.2 s; the metrics' y_final is y(2 s)
    kc, = quoted(r"the locus comes nearest s_d at kc = NUM")  # the --check session prints it
    mp, ts_ms = quoted(r"gives a linear step with NUM % overshoot and NUM ms settling \(2 %, over 2 s\)")
    loop = control.feedback(leadlag(float(kc)) * plant(), 1)
    _, y = control.step_response(loop, T=t)
    _, y2 = control.step_response(loop, T=[0.0, 2.0])
    m = step_metrics(t, y, band=0.02, final=float(np.asarray(y2)[-1]))
    assert agrees(mp, m.overshoot) and agrees(ts_ms, 1e3 * m.settling_time)


def test_the_design_figures():
    zeta, mp, ts_ms, re_fast, pole, kc, beta = quoted(
        r"The desired poles -200 ± 450j have damping NUM, which is the paper's NUM % overshoot, and a 2 % settling "
        r"time of 4/200 = NUM ms \(the paper's 10 ms target would need Re s_d = NUM\). With the paper's lead zero "
        r"the pole goes to NUM rather than 750, kc near NUM rather than 11, and its lag zero gives beta = NUM")
    sd = complex(-200, 450)
    z = -sd.real / abs(sd)
    assert agrees(zeta, z) and agrees(mp, 100 * np.exp(-np.pi * z / np.sqrt(1 - z * z)))
    assert agrees(ts_ms, 1e3 * 4 / 200) and agrees(re_fast, -4 / 0.010)
    g = lambda s: 337.5 / (s * s + 8.1 * s + 5994)
    theta_pole = np.angle(sd + 180) - (np.pi - np.angle(g(sd)))  # Ogata: the angle condition
    p_c = sd.real - sd.imag / np.tan(theta_pole)
    kc_lead = 1 / abs((sd + 180) / (sd - p_c) * g(sd))
    assert agrees(pole, -p_c) and abs(kc_lead - float(kc)) < 5
    kp_lead = kc_lead * 180 / -p_c * 337.5 / 5994  # the lead's error constant, without the lag
    assert agrees(beta, 150 / kp_lead)
