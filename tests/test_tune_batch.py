"""gflow tune's batched evaluation: candidates simulated as one batch score as they do alone, and the search's parts."""

from __future__ import annotations

import math

import numpy as np
import pytest

import gflow
import gflow.batch
from gflow import tuning
from gflow.tuning import Evaluation, _Evaluator, find_limits, tune
from gflow.tuning_search import _lhs, model_candidates, surrogate_candidates

from test_linearize import write


def loop(tmp_path, sim="{stop: 2.0, solver: rk4, step: 4.0e-3}", pid="kp: 0.3, ki: 1.0", upper=10.0):
    return write(tmp_path, f"""
        ref: {{type: step, final: 1.0, t_step: 0.1}}
        err: {{type: sum, signs: "+-"}}
        pid: {{type: pid, {pid}}}
        sat: {{type: saturation, lower: {-upper}, upper: {upper}}}
        p:   {{type: transfer_function, num: [10], den: [1, 2, 10]}}
        """, """
        - ref -> err.u1
        - p -> err.u2
        - err -> pid
        - pid -> sat
        - sat -> p
        """, sim=sim)


def evaluator(path, min_pm=None):
    model = gflow.load(path)
    i = tuning.tuned_atom(model, "pid")
    out = tuning._signal_key(model, "p.y", "--output")
    return model, _Evaluator(model, i, "ref.y", "p.y", "itae", 5.0, 0.02, find_limits(model, i, out), min_pm)


def candidates(n, kd=0.0, seed=1):
    rng = np.random.default_rng(seed)
    # from sluggish to overshooting: some meet the 5 % bound, some do not, some end on the limit
    return [{"kp": float(0.3 * math.exp(a)), "ki": float(1.0 * math.exp(b)), "kd": kd}
            for a, b in rng.uniform(-1.5, 2.5, size=(n, 2))]


def assert_same(batched, alone, rel):
    assert len(batched) == len(alone)
    for b, a in zip(batched, alone):
        assert b.gains == a.gains
        assert math.isfinite(a.objective)
        assert b.objective == pytest.approx(a.objective, rel=rel)
        assert b.error_integral == pytest.approx(a.error_integral, rel=rel)
        assert b.metrics.overshoot == pytest.approx(a.metrics.overshoot, rel=rel, abs=1e-9)
        assert b.feasible == a.feasible and b.limited == a.limited


def test_batched_costs_equal_single_runs_fixed_step(tmp_path):
    # a fixed-step solver takes the same steps batched or alone: the costs agree to rounding
    model, ev = evaluator(loop(tmp_path))
    cands = candidates(12)
    batched = ev.many(cands, model.settings)
    assert ev.batches == 1 and ev.batch_why == "" and ev.count == 12
    alone = [ev(g, model.settings) for g in cands]
    assert_same(batched, alone, rel=1e-9)
    assert {e.feasible for e in alone} == {True, False}  # the set spans the bound


def test_batched_costs_equal_single_runs_adaptive(tmp_path):
    # an adaptive solver shares one step sequence in a batch (the worst variant's): the costs agree
    # to the solver's tolerance, not to rounding
    path = loop(tmp_path, sim="{stop: 2.0, solver: rk23, rtol: 1.0e-7, atol: 1.0e-10, max_step: 1.0e-2}",
                pid="kp: 0.3, ki: 1.0, kd: 0.02, n: 1000")
    model, ev = evaluator(path)
    cands = candidates(8, kd=0.02)
    batched = ev.many(cands, model.settings)
    assert ev.batches == 1
    alone = [ev(g, model.settings) for g in cands]
    assert_same(batched, alone, rel=1e-4)
    assert max(abs(b.objective / a.objective - 1) for b, a in zip(batched, alone)) > 0  # really two paths


def test_batched_phase_margins_equal_single_runs(tmp_path):
    model, ev = evaluator(loop(tmp_path), min_pm=60.0)
    cands = candidates(6)
    batched = ev.many(cands, model.settings)
    alone = [ev(g, model.settings) for g in cands]
    assert_same(batched, alone, rel=1e-9)
    assert [b.margins for b in batched] == [a.margins for a in alone]


def test_a_diverging_candidate_scores_infinity_and_leaves_the_others(tmp_path):
    # no limits and a huge gain: the explicit rk4 step blows up on that column only
    path = write(tmp_path, """
        ref: {type: step, final: 1.0, t_step: 0.1}
        err: {type: sum, signs: "+-"}
        pid: {type: pid, kp: 0.3, ki: 1.0}
        p:   {type: transfer_function, num: [10], den: [1, 2, 10]}
        """, """
        - ref -> err.u1
        - p -> err.u2
        - err -> pid
        - pid -> p
        """, sim="{stop: 2.0, solver: rk4, step: 4.0e-3}")
    model, ev = evaluator(path)
    cands = candidates(4) + [{"kp": 1e6, "ki": 1.0, "kd": 0.0}]
    batched = ev.many(cands, model.settings)
    assert ev.batches == 1
    assert batched[-1].objective == math.inf and "NaN or Inf" in batched[-1].failure
    assert ev(cands[-1], model.settings).objective == math.inf
    assert_same(batched[:-1], [ev(g, model.settings) for g in cands[:-1]], rel=1e-9)


def test_a_batch_that_fails_its_check_runs_one_by_one(tmp_path, monkeypatch):
    model, ev = evaluator(loop(tmp_path))
    monkeypatch.setattr(gflow.batch, "check_batch", lambda *a: ("its outputs differ (a test)", []))
    cands = candidates(3)
    got = ev.many(cands, model.settings)
    assert ev.batches == 0 and ev.batch_why == "its outputs differ (a test)"
    assert_same(got, [ev(g, model.settings) for g in cands], rel=0)


def test_the_search_is_the_same_batched_or_alone(tmp_path):
    path = loop(tmp_path)
    a = tune(gflow.load(path), "pid", "p.y", max_evals=70)
    b = tune(gflow.load(path), "pid", "p.y", max_evals=70, batch=False)
    assert a.batches == 2 and b.batches == 0 and a.evaluations == b.evaluations == 70
    assert a.best.gains == pytest.approx(b.best.gains, rel=1e-12)
    assert a.verified.objective == pytest.approx(b.verified.objective, rel=1e-12)
    # the answer is verified alone: the --set line reproduces it
    run = gflow.load(path, set={f"pid.{k}": float(f"{v:.6g}") for k, v in a.best.gains.items()}).run()
    k = run.t >= 0.1
    t, e = run.t[k], np.abs(run["ref.y"] - run["p.y"])[k]
    assert np.trapezoid((t - 0.1) * e, t) == pytest.approx(a.verified.error_integral, rel=1e-4)
    assert a.verified.feasible and a.verified.objective < 0.5 * a.start.objective


def test_latin_hypercube_hits_each_stratum_once():
    u = _lhs(np.random.default_rng(0), 10, 3)
    assert u.shape == (10, 3) and np.all((u >= 0) & (u < 1))
    for col in u.T:
        assert sorted(np.floor(col * 10).astype(int)) == list(range(10))


def fake(z, c, bound_at=None):
    """An evaluation whose log error integral is the quadratic |z - c|^2 (overshoot: 10 % per unit of z[0] past bound_at)."""
    f = math.exp(float(np.sum((z - c) ** 2)))
    over = 0.0 if bound_at is None else max(0.0, 10.0 * (z[0] - bound_at))
    m = type("M", (), {"overshoot": over})()
    return Evaluation({}, f * (1 + 20 * max(0.0, over - 5.0)), f, m, feasible=over <= 5.0)


def test_the_quadratic_model_finds_the_minimum_of_a_quadratic():
    rng = np.random.default_rng(3)
    c = np.array([0.3, -0.2, 0.1])
    Z = rng.uniform(-1, 1, size=(60, 3))
    got = model_candidates(Z, [fake(z, c) for z in Z], np.zeros(3), np.ones(3), 5.0, None, rng, k=1)
    assert len(got) == 1 and np.linalg.norm(got[0] - c) < 0.15


def test_the_quadratic_model_keeps_the_bound():
    # the unconstrained minimum, z0 = 0.8, overshoots 8 %: the 5 % bound is at z0 = 0.5, and the model keeps to it
    rng = np.random.default_rng(4)
    c = np.array([0.8, 0.0])
    Z = rng.uniform(-1, 1, size=(60, 2))
    got = model_candidates(Z, [fake(z, c, bound_at=0.0) for z in Z], np.zeros(2), np.ones(2), 5.0, None, rng, k=3)
    assert got and all(g[0] <= 0.5 + 0.05 for g in got)
    assert max(g[0] for g in got) > 0.3  # it goes up to the bound, not short of it


def test_the_surrogate_proposes_distinct_points_near_the_minimum():
    rng = np.random.default_rng(5)
    c = np.array([0.5, -0.5])
    Z = rng.uniform(-1.5, 1.5, size=(40, 2))
    obj = np.array([fake(z, c).objective for z in Z])
    got = surrogate_candidates(Z, obj, Z[np.argmin(obj)], 0.5, 12, rng, np.full(2, -2.0), np.full(2, 2.0))
    assert got.shape == (12, 2)
    assert len({tuple(np.round(g, 12)) for g in got}) == 12  # none chosen twice
    d = np.linalg.norm(got - c, axis=1)
    assert d.min() < 0.3 < d.max()  # the most exploiting lands near the minimum, the exploring ones away


def test_cli_says_how_the_candidates_ran(tmp_path, capsys):
    from gflow.cli import main
    path = loop(tmp_path)
    assert main(["tune", path, "--block", "pid", "--output", "p.y", "--max-evals", "12"]) == 0
    assert "12 simulations in 1 batch (" in capsys.readouterr().out
    assert main(["tune", path, "--block", "pid", "--output", "p.y", "--max-evals", "12", "--no-batch"]) == 0
    out = capsys.readouterr().out
    assert "12 simulations one by one" in out and "use them: gflow run" in out
