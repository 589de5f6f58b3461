"""System tests: every example diagram runs and matches an independent reference.

References are analytic solutions, scipy's solve_ivp on a hand-written right-hand side,
exact zero-order-hold discretisations (scipy.linalg.expm) stepped event by event, or
python-control's responses of the same linear loop; never gflow's own output.
"""

from __future__ import annotations

import glob
import os

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

import gflow

ROOT = os.path.join(os.path.dirname(__file__), "..")
DIAGRAMS = sorted(glob.glob(os.path.join(ROOT, "diagrams", "*.yaml")))


def path(name: str) -> str:
    return os.path.join(ROOT, "diagrams", name)


@pytest.mark.parametrize("diagram", DIAGRAMS, ids=os.path.basename)
def test_every_example_diagram_checks_and_runs(diagram):
    model = gflow.load(diagram)
    result = model.run()
    assert result.ok, result.error
    assert len(result.t) > 10
    for name in result.names:
        assert np.all(np.isfinite(result[name])), name


def test_mass_spring_damper_matches_the_analytic_step_response():
    r = gflow.load(path("mass_spring_damper.yaml")).run()
    m, b, k, F, t0 = 1.0, 0.5, 4.0, 1.0, 1.0
    wn = np.sqrt(k / m)
    zeta = b / (2 * np.sqrt(k * m))
    wd = wn * np.sqrt(1 - zeta ** 2)
    tau = np.clip(r.t - t0, 0.0, None)
    x = F / k * (1 - np.exp(-zeta * wn * tau) * (np.cos(wd * tau) + zeta / np.sqrt(1 - zeta ** 2) * np.sin(wd * tau)))
    assert np.max(np.abs(r["pos.y"] - x)) < 1e-7
    v = F / k * np.exp(-zeta * wn * tau) * wn ** 2 / wd * np.sin(wd * tau)
    assert np.max(np.abs(r["vel.y"] - v)) < 1e-7


def test_subsystem_loop_matches_python_control():
    import control
    r = gflow.load(path("subsystem_loop.yaml")).run()
    pi = control.tf([1.5, 3.0], [1.0, 0.0])
    plant = control.tf([2.0], [1.0, 1.0])
    loop = control.feedback(pi * plant, 1)
    tau = r.t[r.t >= 0.5] - 0.5
    _, y = control.step_response(loop, T=tau)
    assert np.max(np.abs(r["plant.y"][r.t >= 0.5] - y)) < 1e-6
    assert np.all(r["plant.y"][r.t < 0.5] == 0.0)
    # the subsystem's port and an inner signal are logged under their names
    e = r["ctrl/err.y"]
    assert np.allclose(e, r["ref.y"] - r["plant.y"], atol=1e-12)
    # the subsystem's output port: the control action, r -> u = PI / (1 + PI P)
    _, u = control.step_response(control.feedback(pi, plant), T=tau)
    assert np.max(np.abs(r["ctrl.u"][r.t >= 0.5][1:] - u[1:])) < 1e-6


def _zoh(a, b, T):
    """Exact zero-order-hold discretisation of x' = a x + b u over T."""
    n = a.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = a * T
    M[:n, n:] = b.reshape(n, 1) * T
    E = expm(M)
    return E[:n, :n], E[:n, n]


def test_discrete_pid_on_a_continuous_motor_matches_the_sampled_data_system():
    """PI every 10 ms (backward-Euler integral, clamping at +-12 V) on 1/(0.5 s + 1)."""
    r = gflow.load(path("discrete_pid_motor.yaml")).run()
    T, kp, ki, lo, hi = 0.01, 2.0, 8.0, -12.0, 12.0
    Ad, Bd = _zoh(np.array([[-2.0]]), np.array([2.0]), T)
    x, I = np.zeros(1), 0.0
    ts, ys, us = [], [], []
    for k in range(int(round(3.0 / T)) + 1):
        t = k * T
        ref = 10.0 if t >= 0.1 - 1e-12 else 0.0
        e = ref - x[0]
        rate = ki * T * e
        v = I + rate + kp * e
        if (v > hi and rate > 0) or (v < lo and rate < 0):
            rate = 0.0  # clamping: the integrator holds while the output is pushed beyond a limit
        I += rate
        u = min(max(v, lo), hi)
        ts.append(t), ys.append(x[0]), us.append(u)
        x = Ad @ x + Bd * u
    ts, ys, us = map(np.asarray, (ts, ys, us))
    on_hits = np.isin(np.round(r.t / T, 9), np.round(ts / T, 9))
    assert on_hits.sum() == len(ts)
    assert np.max(np.abs(r["motor.y"][on_hits] - ys)) < 1e-6
    assert np.max(np.abs(r["pid.y"][on_hits] - us)) < 1e-9
    assert us.max() == pytest.approx(12.0)  # the limit binds: anti-windup is exercised


def test_multirate_diagram_matches_an_event_by_event_reference():
    """Sensor ZOH every 1 ms from 0.5 ms, PI every 5 ms on the held samples, continuous plant."""
    r = gflow.load(path("multirate.yaml")).run()
    a = np.array([[0.0, 1.0], [-10.0, -3.0]])
    b = np.array([0.0, 1.0])
    c = np.array([10.0, 0.0])
    kp, ki, Tc, Ts, off = 4.0, 20.0, 5e-3, 1e-3, 5e-4
    events = sorted({round(k * Tc, 12) for k in range(201)} | {round(off + k * Ts, 12) for k in range(1000)}
                    | {0.05})
    x, I, held_sensor, u = np.zeros(2), 0.0, 0.0, 0.0
    t_prev = 0.0
    out_t, out_y = [0.0], [0.0]
    for t in events[1:] if events[0] == 0.0 else events:
        if t > 1.0 + 1e-12:
            break
        Ad, Bd = _zoh(a, b, t - t_prev)
        x = Ad @ x + Bd * u
        t_prev = t
        # at a hit: the sensor samples the plant, then the controller uses the held sample
        if abs((t - off) / Ts - round((t - off) / Ts)) < 1e-6 and t >= off - 1e-12:
            held_sensor = c @ x
        if abs(t / Tc - round(t / Tc)) < 1e-6:
            e = (1.0 if t >= 0.05 - 1e-12 else 0.0) - held_sensor
            I += ki * Tc * e
            u = kp * e + I
        out_t.append(t), out_y.append(c @ x)
    out_t, out_y = np.asarray(out_t), np.asarray(out_y)
    yg = np.interp(out_t, r.t, r["plant.y"])
    on_grid = np.isclose(out_t / 5e-4, np.round(out_t / 5e-4), atol=1e-6)
    assert on_grid.sum() > 100
    assert np.max(np.abs(yg[on_grid] - out_y[on_grid])) < 1e-5


def maglev_rhs(kp, ki, kd, n, vmax):
    def f(t, x):
        y = 337.5 * x[0]
        e = 1.0 - y
        u = kp * e + ki * x[2] + kd * n * (e - x[3])
        u = min(max(u, -vmax), vmax)
        return [x[1], u - 5994.0 * x[0] - 8.1 * x[1], e, n * (e - x[3])]
    return f


def test_maglev_pid_with_the_12_volt_limit_matches_solve_ivp():
    r = gflow.load(path("maglev_pid.yaml"), settings=dict(solver="rk45", rtol=1e-9, atol=1e-12)).run()
    sol = solve_ivp(maglev_rhs(6.55, 149.36, 0.022, 1e4, 12.0), (0, 2.0), np.zeros(4), method="LSODA",
                    rtol=1e-10, atol=1e-13, t_eval=r.t, max_step=1e-3)
    assert np.max(np.abs(r["beam.y"] - 337.5 * sol.y[0])) < 1e-5


def delayed_maglev_by_steps(delay: float, stop: float):
    """The PID loop with the coil command delayed, solved by the method of steps with solve_ivp:
    on each interval [k d, (k + 1) d] the delayed command is the previous interval's dense solution."""
    kp, ki, kd, n = 6.55, 149.36, 0.022, 1e4

    def command(x):  # x = [beam x1, beam x2, integral, filter]
        e = 1.0 - 337.5 * x[0]
        return kp * e + ki * x[2] + kd * n * (e - x[3])

    pieces, x0, t0 = [], np.zeros(4), 0.0
    while t0 < stop - 1e-12:
        t1 = min(t0 + delay, stop)
        past = pieces[-1] if pieces else None

        def f(t, x, past=past):
            v = command(past(t - delay)) if past is not None else 0.0  # the delay's initial 0 before t = d
            e = 1.0 - 337.5 * x[0]
            return [x[1], v - 5994.0 * x[0] - 8.1 * x[1], e, n * (e - x[3])]
        sol = solve_ivp(f, (t0, t1), x0, method="Radau", rtol=1e-10, atol=1e-13, dense_output=True)
        pieces.append(sol.sol)
        x0, t0 = sol.y[:, -1], t1
    return pieces


def test_maglev_pid_with_a_link_delay_matches_the_method_of_steps():
    """maglev_pid_delay.yaml (3 ms between the controller and the coil) against an independent DDE solution."""
    stop, delay = 0.3, 0.003
    r = gflow.load(path("maglev_pid_delay.yaml"), settings=dict(stop=stop, rtol=1e-9, atol=1e-12)).run()
    assert r.ok, r.error
    pieces = delayed_maglev_by_steps(delay, stop)
    want = np.array([337.5 * pieces[min(int(t / delay + 1e-9), len(pieces) - 1)](t)[0] for t in r.t])
    assert np.max(np.abs(r["beam.y"] - want)) < 1e-6 * np.max(np.abs(want))
    assert np.max(np.abs(r["beam.y"] - want)) > 0  # two solutions, not one


def test_the_rig_diagram_oscillates_at_ten_milliseconds_and_settles_with_gentler_gains():
    """The paper's PID sampled at the rig's 10 ms: unstable, bounded by +-12 V; the twin's
    quantisation (8-bit duty, 10-bit ADC) is visible in the logged signals."""
    r = gflow.load(path("maglev_pid_rig.yaml")).run()
    late = r.t > 1.5
    assert np.max(np.abs(r["pid.y"])) == pytest.approx(12.0)
    assert np.ptp(r["beam.y"][late]) > 1.0  # a growing oscillation, not a settled loop
    steps = np.unique(np.round(r["beam/pwm.y"] / (12.0 / 255), 6))
    assert np.allclose(steps, np.round(steps))  # applied volts are whole duty steps
    calm = gflow.load(path("maglev_pid_rig.yaml"), set={"pid.kp": 1.0, "pid.ki": 50.0, "pid.kd": 0.002}).run()
    # settled to within about one ADC count (0.024 mm on the table's slope here): it dithers
    # between the two readings either side of the set point, as a quantised loop does
    assert np.max(np.abs(calm["beam.y"][calm.t > 1.5] - 0.5)) < 0.03
    assert abs(np.mean(calm["beam.y"][calm.t > 1.5]) - 0.5) < 0.01
