"""Nonlinear blocks: clipping, dead zone, rate limiting, quantization, tables, relay, backlash, against analytic results."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import diagnostic_at, diagram, make, out, problems, run

U = np.array([-3.0, -1.0, -0.5, -0.2, 0.0, 0.3, 1.0, 1.7, 4.0])


# --- saturation, dead zone -----------------------------------------------------------------

def test_saturation_clips():
    np.testing.assert_array_equal(out(make("saturation", lower=-1, upper=1.5), 0.0, U), np.clip(U, -1, 1.5))
    assert out(make("saturation", lower="-inf", upper=0.5), 0.0, -1e300) == -1e300


def test_saturation_clips_a_sine_in_a_run():
    text = diagram("""
        s:   {type: sine, amplitude: 2, frequency: 1}
        sat: {type: saturation, lower: -0.5, upper: 1.2}
        """, "- s -> sat", stop=1, solver="rk4", step=0.001, output_step=0.01)
    r = run(text)
    np.testing.assert_allclose(r["sat.y"], np.clip(2 * np.sin(2 * np.pi * r.t), -0.5, 1.2), atol=1e-12)


def test_dead_zone():
    y = out(make("dead_zone", lower=-0.5, upper=1.0), 0.0, U)
    want = np.where(U > 1.0, U - 1.0, np.where(U < -0.5, U + 0.5, 0.0))
    np.testing.assert_array_equal(y, want)


@pytest.mark.parametrize("type_name", ["saturation", "dead_zone"])
def test_lower_above_upper_is_e107_at_lower(type_name):
    d = diagnostic_at(diagram(f"b: {{type: {type_name}, lower: 2, upper: 1}}", stop=1), "lower")
    assert d.code == "E107" and "lower (2) is above upper (1)" in d.what


# --- rate limiter ---------------------------------------------------------------------------

VARYING = {"solver": "rk45", "rtol": 1e-8, "atol": 1e-10, "max_step": 0.05, "output_step": 0.01}


def limited(source: str, rising, falling, **sim):
    # a lightly damped plant in the diagram makes rk45 vary its steps
    text = diagram(f"""
        u:    {source}
        rl:   {{type: rate_limiter, rising: {rising}, falling: {falling}}}
        osc:  {{type: transfer_function, num: [400], den: [1, 2, 400]}}
        """, "- u -> rl\n- rl -> osc", stop=1.5, **sim)
    return run(text)


@pytest.mark.parametrize("sim", [VARYING, {"solver": "euler", "step": 0.003, "output_step": 0.003}])
def test_rate_limiter_follows_the_analytic_ramp_when_the_input_is_faster(sim):
    r = limited("{type: ramp, slope: 10, t_start: 0.2}", 2, -1, **sim)
    np.testing.assert_allclose(r["rl.y"], 2 * np.maximum(r.t - 0.2, 0), rtol=0, atol=1e-12)
    if sim["solver"] == "rk45":
        assert r.stats.max_step_used > 3 * r.stats.min_step_used  # the steps did vary


def test_rate_limiter_falls_at_the_falling_rate():
    r = limited("{type: ramp, slope: -10, t_start: 0.2, initial: 1}", 5, -1.5, **VARYING)
    np.testing.assert_allclose(r["rl.y"], 1 - 1.5 * np.maximum(r.t - 0.2, 0), rtol=0, atol=1e-12)


def ramp_start(t, y, rate, final):
    """The start time of a ramp of slope `rate` through the points strictly between 0 and final."""
    mid = (y > 1e-12) & (y < final - 1e-12)
    assert mid.sum() > 10
    starts = t[mid] - y[mid] / rate
    np.testing.assert_allclose(starts, starts[0], atol=1e-12)  # one straight line of that slope
    return starts[0]


@pytest.mark.parametrize("sim", [VARYING, {"solver": "rk4", "step": 0.001, "output_step": 0.01}])
def test_rate_limiter_turns_a_step_into_a_ramp_of_the_rising_rate(sim):
    # the step lands on the breakpoint and the limiter's state records the input's left
    # limit there, so the ramp starts exactly at the step whatever the step sizes before
    r = limited("{type: step, t_step: 0.3}", 2, -1, **sim)
    t, y = r.t, r["rl.y"]
    assert ramp_start(t, y, 2.0, 1.0) == pytest.approx(0.3, abs=1e-12)
    np.testing.assert_allclose(y, np.clip(2 * (t - 0.3), 0, 1), atol=1e-12)


@pytest.mark.parametrize("sim", [VARYING, {"solver": "rk4", "step": 0.004, "output_step": 0.001}])
def test_rate_limiter_behind_a_zero_order_hold_ramps_from_the_hit(sim):
    """The held input jumps at the hit at 0.01 s: the limiter's state records the left limit there
    too, so the ramp starts at the hit (recording only the value after the hit let the output jump
    by the slope times the step before it: 0.05 with rk45's steps, 0.01 with rk4's)."""
    r = run(diagram("""
        s:  {type: step, final: 1.0, t_step: 0.005}
        h:  {type: zero_order_hold, sample_time: 0.01}
        rl: {type: rate_limiter, rising: 10.0, falling: -10.0}
    """, "- s -> h\n- h -> rl", stop=0.3, **sim))
    np.testing.assert_allclose(r["rl.y"], np.clip(10 * (r.t - 0.01), 0, 1), rtol=0, atol=1e-12)


def test_rate_limiter_step_down_falls_at_falling():
    r = limited("{type: step, t_step: 0.3, initial: 1, final: -1}", 1, -4, **VARYING)
    t, y = r.t, r["rl.y"]
    mid = (y < 1 - 1e-12) & (y > -1 + 1e-12)
    slopes = np.diff(y[mid]) / np.diff(t[mid])
    np.testing.assert_allclose(slopes, -4.0, rtol=1e-9)
    assert y[0] == 1.0 and y[-1] == -1.0


def test_rate_limiter_first_output_is_the_input_and_inf_means_no_limit():
    r = limited("{type: constant, value: 5}", 1, -1, **VARYING)
    assert np.all(r["rl.y"] == 5.0)
    r = limited("{type: step, t_step: 0.3, final: 3}", "inf", -1, **VARYING)
    np.testing.assert_array_equal(r["rl.y"], np.where(r.t >= 0.3, 3.0, 0.0))


def test_rate_limiter_is_pure():
    b = make("rate_limiter", rising=2, falling=-1)
    z = np.array([1.0, 0.5])
    assert out(b, 0.75, 9.0, x=z) == 1.5 and out(b, 0.75, 9.0, x=z) == 1.5
    assert out(b, 0.75, -9.0, x=z) == 0.75
    assert out(b, 0.75, 1.2, x=z) == 1.2
    assert b.block.update(0.75, z, (9.0,), b.params).tolist() == [1.5, 0.75]
    assert z.tolist() == [1.0, 0.5]
    assert b.timing == "major" and b.feedthrough


def test_rate_limiter_falling_must_be_negative():
    d = diagnostic_at(diagram("r: {type: rate_limiter, rising: 1, falling: 2}", stop=1), "falling")
    assert d.code == "E106" and "falling" in d.what and "must be < 0; got 2" in d.what


# --- quantizer ------------------------------------------------------------------------------

def test_quantizer_rounds_to_the_nearest_multiple_halves_away_from_zero():
    q = make("quantizer", interval=0.25)
    u = np.array([0.1, 0.124, 0.125, 0.13, -0.125, -0.3, 1.0, 0.49999999999999994 * 0.25])
    np.testing.assert_array_equal(out(q, 0.0, u), [0, 0, 0.25, 0.25, -0.25, -0.25, 1.0, 0])


def test_quantized_ramp_is_a_staircase():
    text = diagram("r: {type: ramp, slope: 1}\nq: {type: quantizer, interval: 0.3}", "- r -> q",
                        stop=2, solver="rk4", step=0.01, output_step=0.01)
    r = run(text)
    off_half = np.abs((r.t / 0.3) % 1 - 0.5) > 1e-6
    np.testing.assert_allclose(r["q.y"][off_half], 0.3 * np.floor(r.t[off_half] / 0.3 + 0.5), atol=1e-12)


def test_quantizer_interval_must_be_positive():
    assert problems("quantizer", interval=0)[0] == ("interval", "must be > 0; got 0.0")


# --- lookup_1d --------------------------------------------------------------------------------

XT = np.array([0.0, 1.0, 2.5, 4.0, 4.5])
YT = np.array([1.0, 3.0, 2.0, 5.0, 5.0])
UU = np.linspace(-2, 6.5, 171)


def test_lookup_linear_clip_is_numpy_interp():
    b = make("lookup_1d", x=XT.tolist(), y=YT.tolist())
    np.testing.assert_allclose(out(b, 0.0, UU), np.interp(UU, XT, YT), rtol=0, atol=1e-14)


def test_lookup_linear_extrapolate_extends_the_end_segments():
    b = make("lookup_1d", x=XT.tolist(), y=YT.tolist(), extrapolate=True)
    want = np.interp(UU, XT, YT)
    want = np.where(UU < 0, 1 + 2 * UU, want)      # first segment: slope 2
    want = np.where(UU > 4.5, 5.0, want)            # last segment: flat
    np.testing.assert_allclose(out(b, 0.0, UU), want, atol=1e-14)


def test_lookup_pchip_matches_scipy_and_extends_along_the_end_tangent():
    from scipy.interpolate import PchipInterpolator

    ref = PchipInterpolator(XT, YT)
    inside = (UU >= XT[0]) & (UU <= XT[-1])
    clip = make("lookup_1d", x=XT.tolist(), y=YT.tolist(), method="pchip")
    y = out(clip, 0.0, UU)
    np.testing.assert_allclose(y[inside], ref(UU[inside]), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(y[~inside], np.where(UU[~inside] < 0, YT[0], YT[-1]), atol=1e-14)
    ext = make("lookup_1d", x=XT.tolist(), y=YT.tolist(), method="pchip", extrapolate=True)
    d = ref.derivative()
    want = np.where(UU < 0, YT[0] + d(XT[0]) * (UU - XT[0]),
                    np.where(UU > XT[-1], YT[-1] + d(XT[-1]) * (UU - XT[-1]), ref(UU)))
    np.testing.assert_allclose(out(ext, 0.0, UU), want, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("y", [
    [0, 1, 0, 1, 0, 1], [0, 0, 1, 1, 1, 3], [5, 4, 3, 3.5, -2, -2.1], [1, 10, 100, 1000, 1e4, 1e5]])
def test_pchip_slopes_match_scipy(y):
    from scipy.interpolate import PchipInterpolator

    from gflow.blocks.nonlinear import pchip_slopes

    x = np.array([0.0, 0.3, 1.0, 1.2, 3.0, 3.1])
    y = np.asarray(y, dtype=float)
    np.testing.assert_allclose(pchip_slopes(x, y), PchipInterpolator(x, y).derivative()(x), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(pchip_slopes(x[:2], y[:2]), PchipInterpolator(x[:2], y[:2]).derivative()(x[:2]))


def test_lookup_nearest_takes_the_upper_point_on_ties():
    from scipy.interpolate import interp1d

    b = make("lookup_1d", x=XT.tolist(), y=YT.tolist(), method="nearest", extrapolate=True)
    inside = (UU >= XT[0]) & (UU <= XT[-1])
    y = out(b, 0.0, UU)
    np.testing.assert_array_equal(y[inside], interp1d(XT, YT, kind="nearest-up")(UU[inside]))
    assert out(b, 0.0, 0.5) == 3.0 and out(b, 0.0, -10.0) == 1.0 and out(b, 0.0, 10.0) == 5.0


def test_lookup_in_a_run_and_batch():
    text = diagram("""
        s:  {type: sine, amplitude: 3, frequency: 1, offset: 2}
        lk: {type: lookup_1d, x: [0, 1, 2.5, 4, 4.5], y: [1, 3, 2, 5, 5], method: pchip}
        """, "- s -> lk", stop=1, solver="rk4", step=0.01)
    r = run(text)
    from scipy.interpolate import PchipInterpolator

    u = 2 + 3 * np.sin(2 * np.pi * r.t)
    np.testing.assert_allclose(r["lk.y"], PchipInterpolator(XT, YT)(np.clip(u, 0, 4.5)), atol=1e-12)


def test_lookup_x_not_increasing_is_e107_at_x():
    d = diagnostic_at(diagram("t: {type: lookup_1d, x: [0, 1, 1, 2], y: [0, 1, 2, 3]}", stop=1), "x")
    assert d.code == "E107" and "strictly increasing: x[2] = 1 is not above x[1] = 1" in d.what


def test_lookup_lengths_must_match():
    d = diagnostic_at(diagram("t: {type: lookup_1d, x: [0, 1, 2], y: [0, 1]}", stop=1), "y")
    assert d.code == "E107" and "x has 3 points but y has 2" in d.what


def test_lookup_method_is_a_choice():
    assert problems("lookup_1d", x=[0, 1], y=[0, 1], method="cubic")[0][0] == "method"
    assert problems("lookup_1d", x=[0], y=[0])[0][0] == "x"


# --- relay, backlash, friction ----------------------------------------------------------------

def test_relay_hysteresis_on_a_sine():
    text = diagram("""
        s:  {type: sine, frequency: 1}
        r:  {type: relay, on_point: 0.5, off_point: -0.5, on_value: 2, off_value: -1}
        """, "- s -> r", stop=3, solver="rk4", step=0.001, output_step=0.01)
    r = run(text)
    phase = r.t % 1.0
    # sin rises through 0.5 at 1/12 of the period and falls through -0.5 at 7/12
    np.testing.assert_array_equal(r["r.y"], np.where((phase >= 1 / 12) & (phase < 7 / 12), 2.0, -1.0))


def test_relay_keeps_its_state_inside_the_band():
    b = make("relay", on_point=1, off_point=-1)
    off, on = np.array([0.0]), np.array([1.0])
    assert out(b, 0.0, 0.0, x=off) == 0.0 and out(b, 0.0, 0.0, x=on) == 1.0
    assert out(b, 0.0, 1.0, x=off) == 1.0 and out(b, 0.0, -1.0, x=on) == 0.0
    assert b.block.update(0.0, off, (2.0,), b.params).tolist() == [1.0]


def test_relay_off_point_above_on_point_is_e107():
    d = diagnostic_at(diagram("r: {type: relay, on_point: 0, off_point: 1}", stop=1), "off_point")
    assert d.code == "E107" and "off_point (1) is above on_point (0)" in d.what


def test_backlash_on_a_sine():
    text = diagram("""
        s:  {type: sine, frequency: 1}
        b:  {type: backlash, width: 0.4}
        """, "- s -> b", stop=2, solver="rk4", step=0.001, output_step=0.01)
    r = run(text)
    u = np.sin(2 * np.pi * r.t)
    rising = np.cos(2 * np.pi * r.t) > 0
    # the play operator: the output lags the input by half the width and holds at turns
    want = np.where(rising, np.maximum(u - 0.2, -0.8), np.minimum(u + 0.2, 0.8))
    first = r.t < 0.25
    want[first] = np.maximum(u[first] - 0.2, 0.0)  # starts at 0 inside the gap
    np.testing.assert_allclose(r["b.y"], want, atol=1e-4)


def test_coulomb_friction():
    b = make("coulomb_friction", coulomb=0.5, viscous=2)
    np.testing.assert_array_equal(out(b, 0.0, U), 0.5 * np.sign(U) + 2 * U)
    assert problems("coulomb_friction", coulomb=-1)[0][0] == "coulomb"
    lin = make("coulomb_friction", coulomb=0.5, viscous=2, threshold=0.4)
    np.testing.assert_allclose(out(lin, 0.0, U), 0.5 * np.where(np.abs(U) < 0.4, U / 0.4, np.sign(U)) + 2 * U,
                               rtol=1e-15)
    assert np.isnan(out(lin, 0.0, np.nan)) and problems("coulomb_friction", coulomb=1, threshold=-1)[0][0] == "threshold"


@pytest.mark.parametrize("solver", ["rk45", "rosenbrock23"])
def test_a_mass_on_a_spring_with_dry_friction_sticks_where_the_analytic_solution_does(solver):
    """x'' = -x - 0.3 sign(x'), from x = 1 at rest: two half-cycles about the shifted equilibria
    +-0.3 (amplitudes 0.7, then 0.1) end at x = -0.2, where the spring's 0.2 cannot beat the
    friction's 0.3: stuck from t = 2 pi on. With a threshold the run goes through the sticking in
    a few thousand steps; the body creeps at about threshold 0.2 / 0.3 (here 7e-5 per second)."""
    r = run(diagram("""
        f:    {type: coulomb_friction, coulomb: 0.3, threshold: 1.0e-4}
        acc:  {type: sum, signs: "--"}
        vel:  {type: integrator}
        pos:  {type: integrator, x0: 1.0}
    """, "- acc -> vel\n- vel -> pos\n- pos -> acc.u1\n- vel -> f\n- f -> acc.u2", stop=10.0,
        solver=solver, rtol=1e-6, atol=1e-9, output_step=0.01))
    t = r.t
    want = np.where(t < np.pi, 0.3 + 0.7 * np.cos(t), np.where(t < 2 * np.pi, -0.3 - 0.1 * np.cos(t - np.pi), -0.2))
    np.testing.assert_allclose(r["pos.y"], want, rtol=0, atol=2e-3)
    stuck = t > 2 * np.pi + 0.5
    assert np.all(np.abs(r["vel.y"][stuck]) < 1e-4) and r.stats.steps < 20000


@pytest.mark.parametrize("type_name, raw", [
    ("saturation", {"lower": -1, "upper": 1}), ("dead_zone", {"lower": -0.5, "upper": 0.5}),
    ("quantizer", {"interval": 0.3}), ("coulomb_friction", {"coulomb": 1, "viscous": 0.5}), ("coulomb_friction", {"coulomb": 1, "threshold": 0.5}),
    ("lookup_1d", {"x": [-1, 0, 2], "y": [0, 1, -1], "method": "pchip", "extrapolate": True}),
    ("lookup_1d", {"x": [-1, 0, 2], "y": [0, 1, -1], "method": "nearest"}),
    ("lookup_1d", {"x": [-1, 0, 2], "y": [0, 1, -1], "extrapolate": True}),
    ("rate_limiter", {"rising": 1, "falling": -2}), ("relay", {"on_point": 0.5, "off_point": -0.5}),
    ("backlash", {"width": 0.5}),
])
def test_a_batch_gives_what_each_variant_gives(type_name, raw):
    b = make(type_name, **raw)
    x = None
    if b.n_states:
        x = np.repeat(b.x0[:, None], len(U), axis=1)
        if type_name == "rate_limiter":
            x[:, :] = np.array([[0.2], [0.5]])
    batch = np.asarray(out(b, 0.75, U, x=x))
    one = [float(out(b, 0.75, float(v), x=None if x is None else x[:, j].copy())) for j, v in enumerate(U)]
    assert batch.shape == U.shape
    np.testing.assert_array_equal(batch, one)
