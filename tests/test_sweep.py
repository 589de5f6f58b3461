"""Sweeps: specifications, variants, one CSV row per variant, failures as rows, resume, Ctrl-C, traces, CLI, plot."""

from __future__ import annotations

import csv
import math
import os

import numpy as np
import pytest

from gflow import cli
from gflow import sweep as sw
from gflow.errors import UsageError
from gflow.results import Result

HERE = os.path.dirname(os.path.abspath(__file__))
MAGLEV_PID = os.path.join(HERE, "..", "diagrams", "maglev_pid.yaml")
FAST = {"solver": "rk4", "step": 1e-4, "stop": 0.05}

# x' = 1 + k x, x(0) = x0: x(t) = -1/k + (x0 + 1/k) e^(k t); k = 2000 overflows at t ~ 0.35 s
GROW = """\
gflow: 1
name: grow
simulation: {stop: 0.5, solver: rk4, step: 1.0e-3}
blocks:
  one: {type: constant, value: 1.0}
  add: {type: sum, signs: "++"}
  int: {type: integrator}
  k:   {type: gain, k: -1.0}
wires: [one.y -> add.u1, k.y -> add.u2, add.y -> int.u, int.y -> k.u]
log: [one.y, int.y]
"""


@pytest.fixture
def grow(tmp_path):
    p = tmp_path / "grow.yaml"
    p.write_text(GROW)
    return str(p)


def exact(t, k, x0=0.0):
    return -1.0 / k + (x0 + 1.0 / k) * np.exp(k * t)


# --- specifications -----------------------------------------------------------------------

def test_grid_specs():
    assert sw.parse_grid("pid.kp=2:10:9").values == tuple(float(v) for v in range(2, 11))
    assert sw.parse_grid("pid.kd=0.01,0.022,0.05").values == (0.01, 0.022, 0.05)
    np.testing.assert_allclose(sw.parse_grid("pid.n=1e3:1e5:3:log").values, [1e3, 1e4, 1e5], rtol=1e-12)
    assert sw.parse_grid("beam.den[2]", [5000, 6000]).values == (5000.0, 6000.0)
    assert sw.parse_grid("x.k=7").values == (7.0,)
    for bad, words in (("pid.kp=2:10", "start:stop:count"), ("pid.kp=2:10:0", "whole number >= 1"),
                       ("pid.kp=2:10:2.5", "whole number"), ("pid.kp=a,b", "not a number"),
                       ("pid.kp", "needs '='"), ("pid.kp=1:-1:3:log", "positive"), ("pid.kp=inf", "finite")):
        with pytest.raises(UsageError, match=words):
            sw.parse_grid(bad)


def test_random_specs():
    r = sw.parse_random("beam.den[2]=normal(5994, 300)")
    assert (r.key, r.dist, r.a, r.b) == ("beam.den[2]", "normal", 5994.0, 300.0)
    for bad, words in (("k=gauss(1,2)", "unknown distribution"), ("k=normal(1)", "two numbers"),
                       ("k=uniform(2,1)", "low < high"), ("k=normal(1,0)", "> 0"),
                       ("k=lognormal(-1,0.1)", "median > 0"), ("k=normal(1,x)", "not a number")):
        with pytest.raises(UsageError, match=words):
            sw.parse_random(bad)


def test_draws_are_numpys_and_every_grid_point_gets_the_same():
    grid = [sw.parse_grid("a.k=1,2,3")]
    rnd = [sw.parse_random("b.k=normal(10,2)"), sw.parse_random("c.k=uniform(0,1)")]
    vs = sw.generate_variants(grid, rnd, 4, seed=11)
    assert len(vs) == 12
    rng = np.random.default_rng(11)
    nb, uc = rng.normal(10, 2, 4), rng.uniform(0, 1, 4)
    for i, v in enumerate(vs):
        assert v["a.k"] == [1.0, 2.0, 3.0][i // 4]
        assert v["b.k"] == nb[i % 4] and v["c.k"] == uc[i % 4]
    assert sw.generate_variants(grid, rnd, 4, seed=11) == vs
    assert sw.generate_variants(grid, rnd, 4, seed=12) != vs


def test_lognormal_has_the_median_and_log_spread_given():
    d = sw.parse_random("k=lognormal(5994, 0.05)").draw(np.random.default_rng(3), 40000)
    assert abs(np.median(d) / 5994 - 1) < 2e-3
    assert abs(np.std(np.log(d)) / 0.05 - 1) < 2e-2
    u = sw.parse_random("k=uniform(2, 4)").draw(np.random.default_rng(3), 40000)
    assert 2 <= u.min() and u.max() <= 4 and abs(u.mean() - 3) < 0.02


def test_variant_generation_mistakes():
    g = [sw.parse_grid("a.k=1,2")]
    with pytest.raises(UsageError, match="needs --samples"):
        sw.generate_variants(g, [sw.parse_random("b.k=normal(1,1)")], None, 1)
    with pytest.raises(UsageError, match="without --random"):
        sw.generate_variants(g, [], 5, 1)
    with pytest.raises(UsageError, match="swept twice"):
        sw.generate_variants(g + g, [], None, 1)
    with pytest.raises(UsageError, match="nothing to sweep"):
        sw.generate_variants([], [], None, 1)


# --- sweeps ------------------------------------------------------------------------------------

def test_a_row_per_variant_with_parameters_and_metrics(grow, tmp_path):
    out = str(tmp_path / "s.csv")
    res = sw.sweep(grow, grid={"k.k": [-1.0, -2.0], "int.x0": "0:1:3"}, metrics=["int.y"], reference=1.0, out=out)
    assert res.total == 6 and len(res.rows) == 6 and not res.failed and not res.interrupted
    cols, rows = sw.read_sweep(out)
    assert cols[:4] == ["variant", "k.k", "int.x0", "status"] and cols[-1] == "error"
    assert [r["variant"] for r in rows] == list(range(6))
    for r in rows:
        k, x0 = r["k.k"], r["int.x0"]
        final = exact(0.5, k, x0)
        assert r["status"] == "ok" and r["error"] == ""
        assert math.isclose(r["int.y.final"], final, abs_tol=1e-9)
        assert math.isclose(r["int.y.ess"], abs(1.0 - final), abs_tol=1e-9)
        # iae = integral |1 - x| dt, x(t) from the formula, trapezoid on the 1 ms grid
        t = np.linspace(0, 0.5, 501)
        e = np.abs(1.0 - exact(t, k, x0))
        assert math.isclose(r["int.y.iae"], float(np.sum(np.diff(t) * (e[1:] + e[:-1]) / 2)), rel_tol=1e-6)
    assert res.column("final").shape == (6,)


def test_failed_variants_are_rows_and_the_sweep_goes_on(grow, tmp_path):
    out = str(tmp_path / "s.csv")
    res = sw.sweep(grow, grid={"k.k": [-1.0, 2000.0, -2.0]}, metrics=["int.y"], out=out)
    assert [r["status"] for r in res.rows] == ["ok", "failed", "ok"]
    bad = res.rows[1]
    assert "Inf" in bad["error"] and "\n" not in bad["error"]
    assert all(math.isnan(bad[c]) for c in res.metrics)
    assert math.isclose(res.rows[2]["int.y.final"], exact(0.5, -2.0), abs_tol=1e-9)
    assert "1 failed" in res.summary() and "first failure: variant 1" in res.summary()


def test_invalid_values_become_error_rows(tmp_path):
    res = sw.sweep(MAGLEV_PID, grid={"pid.n": [-5.0, 1e4]}, settings=FAST, out=str(tmp_path / "s.csv"))
    assert res.rows[0]["status"] == "failed" and "must be > 0" in res.rows[0]["error"]
    assert res.rows[1]["status"] == "ok"


def test_mistakes_are_found_before_anything_runs(grow, tmp_path):
    for kw, words in (({"grid": {"k.kk": [1.0]}}, "did you mean 'k'"),
                      ({"grid": {"k.k": [1.0]}, "metrics": ["int.z"]}, "not logged"),
                      ({"grid": {"k.k": [1.0]}, "best": "overshoot"}, "no metric"),
                      ({"grid": {"k.k": [1.0]}, "out": "x.txt"}, "CSV"),
                      ({"grid": {"k.k": [1.0]}, "keep_traces": 2, "metrics": ["int.y"], "out": "x.csv"}, "--best")):
        with pytest.raises(UsageError, match=words):
            sw.sweep(grow, **kw)
    out = tmp_path / "exists.csv"
    out.write_text("x\n")
    with pytest.raises(UsageError, match="--resume"):
        sw.sweep(grow, grid={"k.k": [1.0]}, out=str(out))


def _rows_without_time(path):
    with open(path, newline="") as f:
        return sorted(tuple(r) for r in csv.reader(f))


def test_resume_runs_only_what_is_missing(grow, tmp_path):
    full = str(tmp_path / "full.csv")
    spec = dict(grid={"k.k": [-1.0, -2.0, -3.0]}, random={"int.x0": "uniform(0, 1)"}, samples=3, metrics=["int.y"])
    sw.sweep(grow, seed=5, out=full, **spec)
    cut = str(tmp_path / "cut.csv")
    lines = open(full).read().splitlines(keepends=True)
    # an interrupted sweep: 4 rows, then half a row with no newline
    open(cut, "w").write("".join(lines[:5]) + lines[5][:12])
    res = sw.sweep(grow, out=cut, resume=True, **spec)  # the seed comes from the file's seed column
    assert res.seed == 5 and res.resumed == 4 and len(res.rows) == 9
    assert _rows_without_time(cut) == _rows_without_time(full)
    again = sw.sweep(grow, out=cut, resume=True, **spec)
    assert again.resumed == 9 and _rows_without_time(cut) == _rows_without_time(full)


def test_resume_refuses_another_sweeps_file(grow, tmp_path):
    out = str(tmp_path / "s.csv")
    sw.sweep(grow, grid={"k.k": [-1.0, -2.0]}, out=out)
    with pytest.raises(UsageError, match="variant 1 has k.k = -2.0"):
        sw.sweep(grow, grid={"k.k": [-1.0, -3.0]}, out=out, resume=True)
    with pytest.raises(UsageError, match="columns differ"):
        sw.sweep(grow, grid={"k.k": [-1.0, -2.0]}, metrics=["int.y"], out=out, resume=True)


def test_ctrl_c_keeps_the_rows_finished(grow, tmp_path, monkeypatch):
    import gflow.batch as batch
    real = batch.simulate
    calls = []

    def interrupted_on_the_third(system, settings, **kw):
        calls.append(1)
        if len(calls) == 3:  # Ctrl-C inside the run: simulate returns what it had, interrupted
            return Result(np.zeros(0), {}, interrupted=True)
        return real(system, settings, **kw)

    monkeypatch.setattr(batch, "simulate", interrupted_on_the_third)
    out = str(tmp_path / "s.csv")
    spec = dict(grid={"k.k": [-1.0, -2.0, -3.0, -4.0]}, batch=False, out=out)
    res = sw.sweep(grow, **spec)
    assert res.interrupted and len(res.rows) == 2
    assert [r["variant"] for r in sw.read_sweep(out)[1]] == [0, 1]
    monkeypatch.setattr(batch, "simulate", real)
    res = sw.sweep(grow, resume=True, **spec)
    assert not res.interrupted and res.resumed == 2 and [r["variant"] for r in sw.read_sweep(out)[1]] == [0, 1, 2, 3]


def test_best_and_kept_traces(grow, tmp_path):
    out = str(tmp_path / "s.csv")
    res = sw.sweep(grow, grid={"k.k": [-1.0, -4.0, -2.0, -8.0]}, metrics=["int.y"], reference=0.25, out=out,
                   best="ess", keep_traces=2, trace_variants=[0])
    # |0.25 - x(0.5)|, x(0.5) = (1 - e^(k/2)) / -k: k = -4 is 0.034 off, -2 0.066, -8 0.127, -1 0.143
    assert [r["k.k"] for r in res.best("ess", 2)] == [-4.0, -2.0]
    assert "best 4 by int.y.ess (smallest first)" in res.summary(best="ess")
    assert res.traces == str(tmp_path / "s.npz")
    with np.load(res.traces) as z:
        assert list(z["variant"]) == [1, 2, 0]
        np.testing.assert_array_equal(z["param:k.k"], [-4.0, -2.0, -1.0])
        assert z["int.y"].shape == (3, len(z["t"]))
        for j, k in enumerate((-4.0, -2.0, -1.0)):
            np.testing.assert_allclose(z["int.y"][j], exact(z["t"], k), rtol=0, atol=1e-9)


def test_local_processes_give_the_same_rows(tmp_path):
    a, b = str(tmp_path / "a.csv"), str(tmp_path / "b.csv")
    spec = dict(grid={"pid.kp": [4.0, 8.0]}, random={"beam.den[2]": "normal(5994, 300)"}, samples=3, seed=2,
                metrics=["beam.y"], settings=FAST)
    one = sw.sweep(MAGLEV_PID, out=a, **spec)
    two = sw.sweep(MAGLEV_PID, out=b, workers=2, **spec)
    assert len(two.reports) == 2  # two chunks, one per worker
    assert _rows_without_time(a) == _rows_without_time(b) and len(one.rows) == 6


# --- command line ------------------------------------------------------------------------------

def test_cli_sweep_progress_summary_and_quiet(grow, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("gflow.sweep.progress._is_terminal", lambda stream: True)  # the bar is for terminals
    out = str(tmp_path / "s.csv")
    args = ["sweep", grow, "--grid", "k.k=-1,-2,-4", "--metrics", "int.y", "--reference", "1", "--out", out]
    assert cli.main(args + ["--best", "iae"]) == 0
    cap = capsys.readouterr()
    assert "\r" in cap.err and cap.err.count("\n") == 1 and "3/3 100%" in cap.err
    assert "best 3 by int.y.iae" in cap.out and "3 of 3 variants (3 ok, 0 failed)" in cap.out
    assert cli.main(args + ["--overwrite", "--quiet"]) == 0
    cap = capsys.readouterr()
    assert cap.err == "" and cap.out == ""
    assert cli.main(args) == 2  # the file exists
    assert "--resume" in capsys.readouterr().err
    assert cli.main(["sweep", grow, "--grid", "k.kk=1", "--out", str(tmp_path / "t.csv")]) == 2
    assert "did you mean 'k'" in capsys.readouterr().err


def test_cli_random_beam_stiffness(tmp_path, capsys):
    out = str(tmp_path / "mc.csv")
    assert cli.main(["sweep", MAGLEV_PID, "--grid", "pid.kp=4:8:2", "--random", "beam.den[2]=normal(5994,300)",
                     "--samples", "3", "--seed", "1", "--metrics", "beam.y", "--solver", "rk4", "--step", "1e-4",
                     "--stop", "0.05", "--out", out, "-q"]) == 0
    cols, rows = sw.read_sweep(out)
    assert cols[:5] == ["variant", "seed", "pid.kp", "beam.den[2]", "status"]
    draws = np.random.default_rng(1).normal(5994, 300, 3)
    assert [r["beam.den[2]"] for r in rows] == list(draws) * 2
    assert all(r["status"] == "ok" and r["seed"] == 1 for r in rows)


def test_plot_of_a_sweep(grow, tmp_path):
    out = str(tmp_path / "s.csv")
    sw.sweep(grow, grid={"k.k": [-1.0, -2.0, -4.0], "int.x0": [0.0, 0.5]}, metrics=["int.y"], out=out)
    png = str(tmp_path / "p.png")
    assert sw.plot_sweep_file(out, "k.k", "final", png) == png
    assert open(png, "rb").read(8) == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(UsageError, match="--x and --y"):
        sw.plot_sweep_file(out, None, "final", png)
    with pytest.raises(UsageError, match="no column"):
        sw.plot_sweep_file(out, "k.k", "finale", png)
    assert sw.is_sweep_csv(out) and not sw.is_sweep_csv(png)
    # gflow plot knows a sweep's CSV by its header
    png2 = str(tmp_path / "cli.png")
    assert cli.main(["plot", out, "--x", "k.k", "--y", "final", "-o", png2]) == 0
    assert open(png2, "rb").read(8) == b"\x89PNG\r\n\x1a\n"
    assert cli.main(["plot", out, "-o", png2]) == 2


def test_a_metric_axis_says_its_unit():
    from gflow.sweep.metrics import metric_label
    assert metric_label("beam.y.overshoot") == "beam.y.overshoot [%]"
    assert metric_label("beam.y.settling") == "beam.y.settling [s]"
    assert metric_label("beam.y.final") == "beam.y.final"  # in the signal's own units, which the CSV does not say
