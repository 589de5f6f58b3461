"""Sampled blocks against scipy.signal.dlsim, exact zero-order-hold solutions and their difference equations."""

import numpy as np
import pytest

from helpers import codes, diagnostics, diagram, make, problems, run

T = 0.1


def sine(t, f=0.8, amplitude=1.0):
    return amplitude * np.sin(2 * np.pi * f * t)


def test_unit_delay_shifts_by_one_sample():
    r = run(diagram(f"""
        u: {{type: sine, frequency: 0.8}}
        z: {{type: unit_delay, sample_time: {T}, x0: 0.75}}
    """, "- u -> z", stop=2.0, solver="rk4", step=0.05, output_step=T))
    hits = r.t  # the logging grid is the sample grid
    np.testing.assert_allclose(hits, np.arange(21) * T, atol=1e-12)
    np.testing.assert_allclose(r["z.y"][0], 0.75)
    np.testing.assert_allclose(r["z.y"][1:], sine(hits[:-1]), rtol=0, atol=1e-12)
    assert not make("unit_delay", sample_time=T).feedthrough


def test_unit_delay_holds_between_hits_and_honours_the_offset():
    off = 0.03
    r = run(diagram(f"""
        u: {{type: ramp, slope: 2.0}}
        z: {{type: unit_delay, sample_time: {T}, offset: {off}, x0: -1}}
    """, "- u -> z", stop=1.0, solver="rk4", step=0.01, output_step=0.01))
    t, y = r.t, r["z.y"]
    k = np.floor((t - off) / T + 1e-9)          # index of the last hit at or before t (-1: none yet)
    expected = np.where(k >= 1, 2.0 * (off + (k - 1) * T), -1.0)
    np.testing.assert_allclose(y, expected, rtol=0, atol=1e-12)


def test_an_accumulator_loop_through_a_unit_delay_is_legal():
    # y[k] = y[k-1] + 1 closed through the delay: no algebraic loop, counts the hits
    r = run(diagram(f"""
        one: {{type: constant, value: 1}}
        add: {{type: sum}}
        z: {{type: unit_delay, sample_time: {T}}}
    """, "- one -> add.u1\n- z -> add.u2\n- add -> z", stop=1.0, solver="rk4", step=T, output_step=T))
    np.testing.assert_allclose(r["z.y"], np.arange(len(r.t)), atol=1e-12)


def test_zero_order_holds_feeding_continuous_plants_at_two_rates():
    # Two ZOHs at different rates (one with an offset) feed first-order plants; between hits
    # the plant input is constant, so y(t + dt) = u + (y(t) - u) exp(-dt / tau) exactly.
    tau, f = 0.2, 1.3
    T1, T2, off2 = 0.01, 0.025, 0.005
    r = run(diagram(f"""
        u: {{type: sine, frequency: {f}, offset: 0.5}}
        h1: {{type: zero_order_hold, sample_time: {T1}}}
        h2: {{type: zero_order_hold, sample_time: {T2}, offset: {off2}}}
        p1: {{type: transfer_function, num: [1], den: [{tau}, 1]}}
        p2: {{type: transfer_function, num: [1], den: [{tau}, 1]}}
    """, "- u -> h1\n- u -> h2\n- h1 -> p1\n- h2 -> p2", stop=1.0,
        solver="rk45", rtol=1e-10, atol=1e-12, output_step=0.005))

    def exact(period, offset):
        hits = offset + period * np.arange(int(np.ceil((1.0 - offset) / period)) + 1)
        events = np.unique(np.concatenate([[0.0], hits[hits <= 1.0], r.t]))
        held, y, out = 0.5 + sine(0.0, f, 1.0), 0.0, {}  # before the first hit: u(0), as sampled at the start
        for a, b in zip(events[:-1], events[1:]):
            out[a] = y
            if np.any(np.isclose(a, hits, atol=1e-12)):
                held = 0.5 + sine(a, f)
            y = held + (y - held) * np.exp(-(b - a) / tau)
        out[events[-1]] = y
        return np.array([out[t] for t in r.t])

    np.testing.assert_allclose(r["p1.y"], exact(T1, 0.0), rtol=0, atol=1e-8)
    np.testing.assert_allclose(r["p2.y"], exact(T2, off2), rtol=0, atol=1e-8)
    on_hits = np.isclose((r.t / T1) % 1.0, 0.0, atol=1e-9) | np.isclose((r.t / T1) % 1.0, 1.0, atol=1e-9)
    np.testing.assert_allclose(r["h1.y"][on_hits], 0.5 + sine(r.t[on_hits], f), atol=1e-12)


def test_discrete_transfer_function_matches_dlsim():
    from scipy import signal
    num, den = [0.5, 0.2], [1.0, -1.2, 0.5]
    r = run(diagram(f"""
        u: {{type: sine, frequency: 0.8}}
        g: {{type: discrete_transfer_function, num: {num}, den: {den}, sample_time: {T}}}
    """, "- u -> g", stop=3.0, solver="rk4", step=T, output_step=T))
    _, y = signal.dlsim((num, den, T), sine(r.t), r.t)
    np.testing.assert_allclose(r["g.y"], y[:, 0], rtol=0, atol=1e-12)
    assert not make("discrete_transfer_function", num=num, den=den, sample_time=T).feedthrough


def test_biproper_discrete_transfer_function_has_feedthrough():
    from scipy import signal
    num, den = [2.0, 0.5, -0.1], [1.0, -0.3, 0.02]
    r = run(diagram(f"""
        u: {{type: sine, frequency: 0.8}}
        g: {{type: discrete_transfer_function, num: {num}, den: {den}, sample_time: {T}}}
    """, "- u -> g", stop=3.0, solver="rk4", step=T, output_step=T))
    _, y = signal.dlsim((num, den, T), sine(r.t), r.t)
    np.testing.assert_allclose(r["g.y"], y[:, 0], rtol=0, atol=1e-12)
    assert make("discrete_transfer_function", num=num, den=den, sample_time=T).feedthrough


def test_discrete_state_space_matches_dlsim_with_initial_state():
    from scipy import signal
    a, b, c, d = [[0.9, 0.2], [-0.1, 0.7]], [[0.0], [1.0]], [[1.0, 0.5]], [[0.25]]
    r = run(diagram(f"""
        u: {{type: sine, frequency: 0.8}}
        g: {{type: discrete_state_space, a: {a}, b: {b}, c: {c}, d: {d}, x0: [1, -2], sample_time: {T}}}
    """, "- u -> g", stop=3.0, solver="rk4", step=T, output_step=T))
    _, y, _ = signal.dlsim((np.array(a), np.array(b), np.array(c), np.array(d), T), sine(r.t), r.t, x0=[1, -2])
    np.testing.assert_allclose(r["g.y"], y[:, 0], rtol=0, atol=1e-12)
    assert make("discrete_state_space", a=a, b=b, c=c, d=d, sample_time=T).feedthrough
    assert not make("discrete_state_space", a=a, b=b, c=c, sample_time=T).feedthrough


def test_discrete_linearize_gives_the_discrete_matrices():
    num, den = [0.5, 0.2], [1.0, -1.2, 0.5]
    b = make("discrete_transfer_function", num=num, den=den, sample_time=T, offset=0.02)
    A, B, C, D = b.block.linearize(b.params)
    assert b.timing == (T, 0.02)  # the period of the discrete matrices
    for w in (0.3, 2.0, 9.0):
        z = np.exp(1j * w * T)
        H = (C @ np.linalg.solve(z * np.eye(2) - A, B) + D)[0, 0]
        np.testing.assert_allclose(H, np.polyval(num, z) / np.polyval(den, z), rtol=1e-12)
    A, B, C, D = make("unit_delay", sample_time=T).block.linearize(None)
    z = np.exp(0.7j)
    np.testing.assert_allclose((C @ np.linalg.solve(z * np.eye(1) - A, B) + D)[0, 0], 1 / z, rtol=1e-12)


def test_sample_time_must_be_positive_and_transfer_function_causal():
    found = diagnostics(diagram("""
        u: {type: step}
        z: {type: unit_delay, sample_time: -0.1}
        h: {type: zero_order_hold}
        g: {type: discrete_transfer_function, num: [1, 0, 0], den: [1, 0.5], sample_time: 0.1}
    """, "- u -> z\n- u -> h\n- u -> g", stop=1.0))
    assert sorted(dg.code for dg in found) == ["E105", "E106", "E107"]
    causal = next(dg for dg in found if dg.code == "E107")
    assert "improper" in causal.what and "delay" in causal.fix
    assert problems("unit_delay", sample_time=0.1, offset=-1)[0][0] == "offset"


def test_discrete_state_space_sizes_are_checked():
    assert problems("discrete_state_space", a=[[1, 0], [0, 1]], b=[[1]], c=[[1, 0]], sample_time=0.1)[0][0] == "b"
    assert "E107" in codes(diagram("""
        u: {type: step}
        g: {type: discrete_state_space, a: [[0.5]], b: [[1]], c: [[1, 2]], sample_time: 0.1}
    """, "- u -> g", stop=1.0))


def test_sampled_blocks_run_a_batch_of_variants():
    b = make("discrete_transfer_function", num=[0.5, 0.2], den=[1.0, -1.2, 0.5], sample_time=T)
    blk, p = b.block, b.params
    x = np.array([[0.1, 0.2, 0.3], [1.0, -1.0, 0.5]])
    u = (np.array([1.0, 2.0, 3.0]),)
    batch = blk.update(0, x, u, p)
    for k in range(3):
        np.testing.assert_allclose(batch[:, k], blk.update(0, x[:, k], (u[0][k],), p), rtol=1e-15)
    d = make("unit_delay", sample_time=T)
    z = np.array([[4.0, 5.0]])
    y = d.block.output(0, z, None, d.params)
    z[0, 0] = -1.0  # the engine updates states in place: the held output must not follow
    np.testing.assert_array_equal(y, [4.0, 5.0])


# --- discrete integrator ---------------------------------------------------------------------

@pytest.mark.parametrize("method,num,den", [
    ("forward_euler", [1.0], [1.0, -1.0]),           # T / (z - 1)
    ("backward_euler", [1.0, 0.0], [1.0, -1.0]),     # T z / (z - 1)
    ("trapezoidal", [0.5, 0.5], [1.0, -1.0]),        # T/2 (z + 1) / (z - 1)
])
def test_discrete_integrator_is_its_z_transfer_function(method, num, den):
    """Each rule against scipy.signal.dlsim of its z-domain form, gain 2, on the sampled sine, from x0 0."""
    from scipy.signal import dlsim
    gain = 2.0
    r = run(diagram(f"""
        u: {{type: sine, frequency: 0.8}}
        i: {{type: discrete_integrator, sample_time: {T}, method: {method}, gain: {gain}}}
    """, "- u -> i", stop=2.0, solver="rk4", step=0.05, output_step=T))
    k = np.arange(21)
    _, y = dlsim((gain * T * np.array(num), den, T), sine(k * T), t=k * T)
    np.testing.assert_allclose(r["i.y"], y[:, 0], rtol=0, atol=1e-12)


def test_discrete_integrator_of_a_constant_is_a_staircase_ramp_from_x0():
    r = run(diagram(f"""
        u: {{type: constant, value: 3.0}}
        i: {{type: discrete_integrator, sample_time: {T}, x0: -1.0}}
    """, "- u -> i", stop=1.0, solver="rk4", step=0.05, output_step=0.05))
    k = np.floor(r.t / T + 1e-9)
    np.testing.assert_allclose(r["i.y"], -1.0 + 3.0 * T * k, rtol=0, atol=1e-12)  # held between hits


def test_discrete_integrator_limits_hold_the_state_without_windup():
    """+1 for 1 s then -1: the integral stops at upper 0.5 and leaves it at once when the input turns."""
    r = run(diagram(f"""
        u: {{type: step, initial: 1.0, final: -1.0, t_step: 1.0}}
        i: {{type: discrete_integrator, sample_time: {T}, method: backward_euler, lower: -0.3, upper: 0.5}}
    """, "- u -> i", stop=2.5, solver="rk4", step=0.05, output_step=T))
    y, t = r["i.y"], r.t
    k = np.round(t / T)
    up = np.minimum(T * (k + 1), 0.5)
    want = np.where(t < 1.0 - 1e-9, up, np.maximum(0.5 - T * (k - 9), -0.3))
    np.testing.assert_allclose(y, want, rtol=0, atol=1e-12)


def test_discrete_integrator_checks_its_limits():
    [(name, text)] = problems("discrete_integrator", sample_time=T, lower=1.0, upper=0.0)
    assert name == "lower" and "lower (1) is not below upper (0)" in text
    [(name, text)] = problems("discrete_integrator", sample_time=T, x0=2.0, upper=1.0)
    assert name == "x0" and "outside" in text
