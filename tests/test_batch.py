"""Batched simulation: a batch of variants gives what each variant gives alone, on the paper's loops and analytically."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from gflow import api
from gflow.batch import (declared_values, prepare_variant, resolve_targets, run_alone, run_variants)
from gflow.block import REGISTRY, Block, Param
from gflow.errors import UsageError
from gflow.params import FLOAT

HERE = os.path.dirname(os.path.abspath(__file__))
MAGLEV_PID = os.path.join(HERE, "..", "diagrams", "maglev_pid.yaml")

LEADLAG = """\
gflow: 1
name: maglev_leadlag
simulation: {stop: 0.2, solver: rk23, rtol: 1.0e-6, atol: 1.0e-9, max_step: 1.0e-3, output_step: 1.0e-3}
blocks:
  ref:  {type: step, final: 1.0}
  err:  {type: sum, signs: "+-"}
  comp: {type: lead_lag, kc: 11, lead_zero: -180, lead_pole: -750, lag_zero: -0.001, lag_pole: -0.0001}
  sat:  {type: saturation, lower: -12.0, upper: 12.0}
  beam: {type: transfer_function, num: [337.5], den: [1.0, 8.1, 5994.0]}
wires: [ref.y -> err.u1, beam.y -> err.u2, err.y -> comp.u, comp.y -> sat.u, sat.y -> beam.u]
log: [ref.y, beam.y, sat.y]
"""

# x' = 1 + k x from x0: x(t) = -1/k + (x0 + 1/k) e^(k t); k = 2000 overflows before the stop
GROW = """\
gflow: 1
name: grow
simulation: {{stop: 0.5, solver: {solver}, {step}}}
blocks:
  one: {{type: constant, value: 1.0}}
  add: {{type: sum, signs: "++"}}
  int: {{type: integrator}}
  k:   {{type: gain, k: -1.0}}
wires: [one.y -> add.u1, k.y -> add.u2, add.y -> int.u, int.y -> k.u]
log: [int.y]
"""


def grow(tmp_path, solver="rk4", step="step: 1.0e-3"):
    p = tmp_path / f"grow_{solver}.yaml"
    p.write_text(GROW.format(solver=solver, step=step))
    return str(p)


def exact_grow(t, k, x0=0.0):
    return -1.0 / k + (x0 + 1.0 / k) * np.exp(k * t)


def batch_and_alone(path, keys, variants, settings=None):
    """The batched outcomes and, for each variant, the outcome of running it alone."""
    m = api.load(path, settings=settings or {})
    targets = resolve_targets(m.checked, keys)
    items = list(enumerate(variants))
    outs, reports = run_variants(m.checked, targets, items, m.settings)
    base = {t.atom: declared_values(m.checked, t.atom) for t in targets}
    alone = [run_alone(m.checked, prepare_variant(m.checked, targets, i, v, base, m.settings.stop), m.settings)
             for i, v in items]
    return outs, alone, reports


def test_pid_kp_kd_grid_fixed_step_batched_equals_alone_to_rounding():
    grid = [{"pid.kp": kp, "pid.kd": kd} for kp in (2.0, 6.55, 10.0) for kd in (0.01, 0.05)]
    outs, alone, reports = batch_and_alone(MAGLEV_PID, ["pid.kp", "pid.kd"], grid,
                                           {"solver": "rk4", "step": 1e-4, "stop": 0.2})
    assert [r.batched for r in reports] == [True] and reports[0].size == 6
    ys = []
    for o, a in zip(outs, alone):
        assert o.batched and not o.error and not a.error
        np.testing.assert_allclose(o.result["beam.y"], a.result["beam.y"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(o.result["sat.y"], a.result["sat.y"], rtol=0, atol=1e-10)
        np.testing.assert_array_equal(o.result.t, a.result.t)
        ys.append(a.result["beam.y"])
    # the variants really differ (far more than the agreement asked above)
    assert min(np.max(np.abs(ys[i] - ys[j])) for i in range(6) for j in range(i)) > 1e-4


def test_pid_grid_adaptive_batched_equals_alone_to_tolerance():
    """rk23 as the diagram says: one step sequence for the batch, controlled by the worst variant."""
    grid = [{"pid.kp": kp, "pid.kd": kd} for kp in (2.0, 10.0) for kd in (0.01, 0.05)]
    outs, alone, _ = batch_and_alone(MAGLEV_PID, ["pid.kp", "pid.kd"], grid, {"stop": 0.2})
    rtol = 1e-6
    for o, a in zip(outs, alone):
        y = a.result["beam.y"]
        gap = np.max(np.abs(o.result["beam.y"] - y))
        assert gap <= 20 * rtol * np.max(np.abs(y))
        # worst-variant control: the batch's steps are at least as many as any variant's alone
        assert o.result.stats.steps >= 0.98 * a.result.stats.steps
    assert outs[0].result.stats.steps >= max(a.result.stats.steps for a in alone) * 0.98


def test_random_beam_stiffness_batched_equals_alone():
    """An element of a vector parameter, beam.den[2], drawn at random: the companion form takes it stacked."""
    rng = np.random.default_rng(7)
    draws = [{"beam.den[2]": float(v)} for v in rng.normal(5994.0, 300.0, 5)]
    outs, alone, reports = batch_and_alone(MAGLEV_PID, ["beam.den[2]"], draws,
                                           {"solver": "rk4", "step": 1e-4, "stop": 0.2})
    assert reports[0].batched
    for o, a, d in zip(outs, alone, draws):
        np.testing.assert_allclose(o.result["beam.y"], a.result["beam.y"], rtol=0, atol=1e-12)
    # the swept stiffness shows in the response: the first peak moves with sqrt(den[2])
    spread = np.ptp([np.argmax(o.result["beam.y"]) for o in outs])
    assert spread >= 1


def test_leadlag_kc_and_stiffness_batched_equals_alone(tmp_path):
    p = tmp_path / "maglev_leadlag.yaml"
    p.write_text(LEADLAG)
    variants = [{"comp.kc": kc, "beam.den[2]": k} for kc in (8.0, 11.0, 14.0) for k in (5700.0, 6300.0)]
    outs, alone, reports = batch_and_alone(str(p), ["comp.kc", "beam.den[2]"], variants)
    assert reports[0].batched and reports[0].size == 6
    for o, a in zip(outs, alone):
        y = a.result["beam.y"]
        assert np.max(np.abs(o.result["beam.y"] - y)) <= 20e-6 * np.max(np.abs(y))


def test_sampled_pid_batches_its_discrete_state(tmp_path):
    text = open(MAGLEV_PID).read().replace("kd: 0.022, n: 10000}", "kd: 0.022, n: 10000, sample_time: 1.0e-3}")
    text = text.replace("diagram: parts/", "diagram: " + os.path.join(os.path.dirname(MAGLEV_PID), "parts") + "/")
    p = tmp_path / "sampled.yaml"
    p.write_text(text)
    grid = [{"pid.kp": kp} for kp in (3.0, 6.55, 9.0)]
    outs, alone, reports = batch_and_alone(str(p), ["pid.kp"], grid, {"solver": "rk4", "step": 1e-4, "stop": 0.1})
    assert reports[0].batched
    for o, a in zip(outs, alone):
        np.testing.assert_allclose(o.result["pid.y"], a.result["pid.y"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(o.result["beam.y"], a.result["beam.y"], rtol=0, atol=1e-12)


def test_clamping_pid_batches_its_modes(tmp_path):
    """A PID limited to +-1 V on a setpoint it just reaches: each variant's clamp is its own mode,
    decided after every step; batched equals alone, fixed-step to rounding, adaptive to tolerance."""
    text = open(MAGLEV_PID).read().replace("kd: 0.022, n: 10000}", "kd: 0.022, n: 10000, lower: -1.0, upper: 1.0}")
    text = text.replace("diagram: parts/", "diagram: " + os.path.join(os.path.dirname(MAGLEV_PID), "parts") + "/")
    text = text.replace("final: 1.0", "final: 0.055")  # needs 0.98 V at rest: the transient meets the limit
    p = tmp_path / "clamped.yaml"
    p.write_text(text)
    grid = [{"pid.kp": kp, "pid.ki": ki} for kp in (3.0, 9.0) for ki in (20.0, 149.36)]
    for settings, atol in (({"solver": "rk4", "step": 1e-4, "stop": 0.3}, 1e-12), ({"stop": 0.3}, 2e-5)):
        outs, alone, reports = batch_and_alone(str(p), ["pid.kp", "pid.ki"], grid, settings)
        assert reports[0].batched, reports[0]
        for o, a in zip(outs, alone):
            assert a.result["pid.y"].max() == 1.0  # every variant sits at the limit for a while
            np.testing.assert_allclose(o.result["beam.y"], a.result["beam.y"], rtol=0, atol=atol)
        ys = [a.result["beam.y"] for a in alone]  # the variants differ (before the limit holds them)
        assert min(np.max(np.abs(ys[i] - ys[j])) for i in range(4) for j in range(i)) > 1e-4


def test_each_variants_clamp_is_located_in_its_own_step(tmp_path):
    """PI on an error +1 (y = 1 + t) limited to 1.5, 2.5 or 3.5 per variant, rk45: every variant's
    switch ends a step of the batch at its own time, so each output stops exactly at its limit."""
    p = tmp_path / "pi.yaml"
    p.write_text("""\
gflow: 1
name: pi
simulation: {stop: 4.0, solver: rk45, rtol: 1.0e-6, atol: 1.0e-9, output_step: 0.01}
blocks:
  e: {type: constant, value: 1.0}
  c: {type: pid, kp: 1.0, ki: 1.0, upper: 3.0, anti_windup: clamping}
wires: [e -> c]
log: [c.y]
""")
    variants = [{"c.upper": u} for u in (1.5, 2.5, 3.5)]
    outs, alone, reports = batch_and_alone(str(p), ["c.upper"], variants)
    assert reports[0].batched
    for o, a, v in zip(outs, alone, variants):
        t = o.result.t
        np.testing.assert_allclose(o.result["c.y"], np.minimum(1.0 + t, v["c.upper"]), rtol=0, atol=1e-9)
        assert a.result.stats.switches_located == 1
    assert outs[0].result.stats.switches_located == 3


def test_analytic_batch_with_own_initial_states(tmp_path):
    path = grow(tmp_path)
    variants = [{"k.k": k, "int.x0": x0} for k in (-1.0, -3.0) for x0 in (0.0, 2.0)]
    outs, _, reports = batch_and_alone(path, ["k.k", "int.x0"], variants)
    assert reports[0].batched
    for o, v in zip(outs, variants):
        t = o.result.t
        np.testing.assert_allclose(o.result["int.y"], exact_grow(t, v["k.k"], v["int.x0"]), rtol=0, atol=1e-10)


@pytest.mark.parametrize("solver,step,tol", [("rk4", "step: 1.0e-3", 1e-8), ("rk45", "rtol: 1.0e-6, atol: 1.0e-9", 1e-5)])
def test_a_diverging_variant_fails_alone_and_the_batch_goes_on(tmp_path, solver, step, tol):
    path = grow(tmp_path, solver, step)
    variants = [{"k.k": k} for k in (-1.0, 2000.0, -2.0)]
    outs, alone, reports = batch_and_alone(path, ["k.k"], variants)
    assert reports[0].batched
    bad = outs[1]
    assert bad.error and not bad.batched  # re-run alone for its own error
    assert "NaN or Inf" in bad.error or "Inf" in bad.error
    assert bad.error == alone[1].error
    for o, k in ((outs[0], -1.0), (outs[2], -2.0)):
        assert o.batched and not o.error
        np.testing.assert_allclose(o.result["int.y"], exact_grow(o.result.t, k), rtol=0, atol=tol)


def test_variants_of_different_structure_run_in_separate_batches():
    """kd = 0 drops the PID's derivative-filter state: two structures, each batched."""
    grid = [{"pid.kd": kd, "pid.kp": kp} for kd in (0.0, 0.022) for kp in (4.0, 8.0)]
    outs, alone, reports = batch_and_alone(MAGLEV_PID, ["pid.kd", "pid.kp"], grid,
                                           {"solver": "rk4", "step": 1e-4, "stop": 0.05})
    assert sorted(r.size for r in reports) == [2, 2] and all(r.batched for r in reports)
    for o, a in zip(outs, alone):
        np.testing.assert_allclose(o.result["beam.y"], a.result["beam.y"], rtol=0, atol=1e-12)


class _MeanGain(Block):
    """A gain written without the batch in mind: y = mean(k) u mixes the variants' k silently."""

    params = (Param("k", FLOAT, doc="the gain"),)

    def output(self, t, x, u, p):
        return np.mean(p.k) * u[0]


@pytest.fixture
def mean_gain(monkeypatch):
    monkeypatch.setattr(_MeanGain, "type_name", "test_mean_gain")
    monkeypatch.setattr(_MeanGain, "family", "tests")
    monkeypatch.setitem(REGISTRY, "test_mean_gain", _MeanGain)


def test_a_block_that_cannot_take_a_batch_is_found_and_run_alone(tmp_path, mean_gain):
    path = tmp_path / "mean.yaml"
    path.write_text(GROW.format(solver="rk4", step="step: 1.0e-3").replace("type: gain", "type: test_mean_gain"))
    variants = [{"k.k": k} for k in (-1.0, -2.0, -4.0)]
    outs, _, reports = batch_and_alone(str(path), ["k.k"], variants)
    assert [r.batched for r in reports] == [False]
    assert "differ from variant" in reports[0].why
    for o, v in zip(outs, variants):
        assert not o.batched
        np.testing.assert_allclose(o.result["int.y"], exact_grow(o.result.t, v["k.k"]), rtol=0, atol=1e-10)


def test_invalid_values_are_error_rows_not_crashes():
    outs, _, _ = batch_and_alone(MAGLEV_PID, ["pid.n", "pid.kp"],
                                 [{"pid.n": -5.0, "pid.kp": 6.0}, {"pid.n": 1e4, "pid.kp": 6.0}],
                                 {"solver": "rk4", "step": 1e-4, "stop": 0.01})
    assert "must be > 0" in outs[0].error and outs[0].result is None
    assert not outs[1].error and len(outs[1].result.t) == 11


def test_targets_are_checked_with_every_mistake_at_once():
    m = api.load(MAGLEV_PID)
    with pytest.raises(UsageError) as e:
        resolve_targets(m.checked, ["pid.kpp", "bean.den[2]", "beam.den[3]", "sat.lower[0]", "pid", "pid.kp"])
    text = str(e.value)
    assert "did you mean 'kp'" in text
    assert "no block 'bean'" in text and "'beam'" in text
    assert "has 3 elements" in text
    assert "not a list" in text
    assert "'pid' is not BLOCK.PARAM" in text
    assert math.isclose(len(resolve_targets(m.checked, ["beam.den[-1]"])), 1)
    assert resolve_targets(m.checked, ["beam.den[-1]"])[0].index == 2


# a mass-spring-damper as one state_space: x'' = -k x - c x' + u; a[1][0] = -k, a[1][1] = -c
OSCILLATOR = """\
gflow: 1
name: oscillator
simulation: {stop: 3.0, solver: rk4, step: 1.0e-3, output_step: 1.0e-2}
blocks:
  r: {type: step}
  p: {type: state_space, a: [[0.0, 1.0], [-4.0, -0.5]], b: [[0.0], [1.0]], c: [[1.0, 0.0]]}
wires: [r -> p]
log: [p.y]
"""


def test_matrix_elements_are_swept_batched_and_match_python_control(tmp_path):
    """ss.a[1][0] and ss.a[1, 1] (both spellings): the batch runs the stacked matrices column by column,
    and every variant's step response is python-control's for its own matrices."""
    import control
    p = tmp_path / "osc.yaml"
    p.write_text(OSCILLATOR)
    variants = [{"p.a[1][0]": -k, "p.a[1, 1]": -c} for k in (2.0, 4.0, 9.0) for c in (0.5, 2.0)]
    outs, alone, reports = batch_and_alone(str(p), ["p.a[1][0]", "p.a[1, 1]"], variants)
    assert [r.batched for r in reports] == [True] and reports[0].size == 6
    for o, a, v in zip(outs, alone, variants):
        assert o.batched and not o.error
        np.testing.assert_allclose(o.result["p.y"], a.result["p.y"], rtol=0, atol=1e-12)
        sys = control.ss([[0.0, 1.0], [v["p.a[1][0]"], v["p.a[1, 1]"]]], [[0.0], [1.0]], [[1.0, 0.0]], 0.0)
        want = control.step_response(sys, T=o.result.t).outputs
        np.testing.assert_allclose(o.result["p.y"], np.ravel(want), rtol=0, atol=1e-9)


def test_matrix_element_targets_say_what_is_wrong():
    m = api.load(MAGLEV_PID)
    with pytest.raises(UsageError) as e:
        resolve_targets(m.checked, ["beam.den[1][0]"])
    assert "not a matrix" in str(e.value) and "beam.den[index]" in str(e.value)


def test_a_matrix_index_outside_the_matrix_is_reported(tmp_path):
    p = tmp_path / "osc.yaml"
    p.write_text(OSCILLATOR)
    m = api.load(str(p))
    with pytest.raises(UsageError) as e:
        resolve_targets(m.checked, ["p.a[2][0]", "p.a", "p.c[0][-3]"])
    text = str(e.value)
    assert "'p.a[2][0]': 'a' is 2x2, so it has no element [2][0]" in text
    assert "an element of the matrix: p.a[row][column]" in text
    assert "'c' is 1x2" in text
    assert resolve_targets(m.checked, ["p.c[0][-1]"])[0].index == (0, 1)


DELAYED = """\
gflow: 1
name: delayed
simulation: {stop: 1.0, solver: rk4, step: 1.0e-3, output_step: 1.0e-2}
blocks:
  s: {type: sine, frequency: 2.0}
  g: {type: gain, k: 1.0}
  d: {type: transport_delay, delay: 0.1}
wires: [s -> g, g -> d]
log: [d.y]
"""


@pytest.mark.parametrize("key,values", [("d.delay", (0.05, 0.1, 0.3)), ("g.k", (0.5, 2.0, -1.0))])
def test_transport_delay_variants_batched_equal_the_shifted_sine(tmp_path, key, values):
    p = tmp_path / "delayed.yaml"
    p.write_text(DELAYED)
    outs, alone, reports = batch_and_alone(str(p), [key], [{key: v} for v in values])
    assert reports[0].batched
    for o, a, v in zip(outs, alone, values):
        delay, k = (v, 1.0) if key == "d.delay" else (0.1, v)
        t = o.result.t
        want = np.where(t >= delay, k * np.sin(4 * np.pi * (t - delay)), 0.0)
        np.testing.assert_allclose(o.result["d.y"], want, rtol=0, atol=1e-9)
        np.testing.assert_allclose(o.result["d.y"], a.result["d.y"], rtol=0, atol=1e-12)


def test_a_delay_buffer_too_small_for_one_variant_fails_that_variant_only(tmp_path):
    """In a batch the variant whose history no longer reaches back goes NaN; it is run again alone, which says why."""
    p = tmp_path / "delayed.yaml"
    p.write_text(DELAYED.replace("delay: 0.1}", "delay: 0.1, buffer_size: 150}"))
    outs, alone, reports = batch_and_alone(str(p), ["d.delay"], [{"d.delay": 0.05}, {"d.delay": 0.2}])
    assert reports[0].batched
    assert not outs[0].error and not alone[0].error
    np.testing.assert_allclose(outs[0].result["d.y"], alone[0].result["d.y"], rtol=0, atol=1e-12)
    assert outs[0].batched and not outs[1].batched
    assert "raise buffer_size (to about" in outs[1].error and "raise buffer_size (to about" in alone[1].error
