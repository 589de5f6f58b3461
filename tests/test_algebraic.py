"""Algebraic loops solved by Newton's method on their cut signals: against closed forms, hand solutions,
python-control and each variant alone; the settings that keep or refuse them; the failures they name."""

from __future__ import annotations

import csv
import os
import textwrap

import numpy as np
import pytest

import gflow
from gflow import api
from gflow.algebraic import TOL
from gflow.batch import resolve_targets, run_variants
from gflow.check import check_diagram
from gflow.cli import main
from gflow.errors import DiagnosticSink, DiagramError
from gflow.library import load_library
from gflow.linearize import linearize
from gflow.loader import load_diagram_text
from gflow.loops import order_blocks
from gflow.plan import build_plan

load_library()
ROOT = os.path.join(os.path.dirname(__file__), "..")

GAIN_LOOP = """\
gflow: 1
simulation: {{stop: 1.0, solver: rk4, step: 1.0e-2{extra}}}
blocks:
  ref: {{type: step, t_step: 0.5, final: {u}}}
  err: {{type: sum, signs: "+-"}}
  k:   {{type: gain, k: {k}}}
wires:
  - ref.y -> err.u1
  - err.y -> k.u
  - k.y -> err.u2
"""


def load(tmp_path, text: str, name: str = "d.yaml", **settings):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return gflow.load(str(p), settings=settings)


def gain_loop(tmp_path, k=3.0, u=2.0, extra=""):
    return load(tmp_path, GAIN_LOOP.format(k=k, u=u, extra=extra))


# --- linear loops against the closed form ---------------------------------------------------

@pytest.mark.parametrize("k", [0.5, 3.0, -0.5, 40.0])
def test_a_gain_fed_back_into_a_sum_gives_u_over_1_plus_k(tmp_path, k):
    r = gain_loop(tmp_path, k=k).run()
    assert r.ok, r.error
    u = np.where(r.t >= 0.5, 2.0, 0.0)
    np.testing.assert_allclose(r["err.y"], u / (1 + k), rtol=0, atol=1e-9)
    np.testing.assert_allclose(r["k.y"], k * u / (1 + k), rtol=0, atol=1e-9)
    # the exact Jacobian (the blocks' D): one Newton iteration for each new input, none while it holds
    (loop,) = r.stats.loops
    assert loop.most == 1 and 1 <= loop.iterations <= 2
    assert loop.solves >= len(r.t)


def test_a_loop_of_two_gains_and_a_sum(tmp_path):
    r = load(tmp_path, """\
        gflow: 1
        simulation: {stop: 1.0, solver: rk4, step: 0.01}
        blocks:
          ref: {type: sine, amplitude: 1.5, frequency: 2.0}
          err: {type: sum, signs: "+-"}
          a:   {type: gain, k: 2.5}
          b:   {type: gain, k: 0.8}
        wires: [ref.y -> err.u1, err.y -> a.u, a.y -> b.u, b.y -> err.u2]
        """).run()
    assert r.ok, r.error
    np.testing.assert_allclose(r["err.y"], r["ref.y"] / (1 + 2.5 * 0.8), rtol=0, atol=1e-9)
    np.testing.assert_allclose(r["b.y"], 2.0 * r["ref.y"] / 3.0, rtol=0, atol=1e-9)


def test_a_loop_through_a_transfer_functions_direct_feedthrough(tmp_path):
    r = load(tmp_path, """\
        gflow: 1
        simulation: {stop: 3.0, solver: rk45, rtol: 1.0e-10, atol: 1.0e-12, output_step: 0.01}
        blocks:
          ref: {type: step, t_step: 0.0}
          err: {type: sum, signs: "+-"}
          tf:  {type: transfer_function, num: [2.0, 1.0], den: [1.0, 3.0]}
        wires: [ref.y -> err.u1, err.y -> tf.u, tf.y -> err.u2]
        """).run()
    assert r.ok, r.error
    # e = r / (1 + G), G = (2 s + 1) / (s + 3): (s + 3) / (3 s + 4), so e(t) = 3/4 - (5/12) exp(-4 t / 3)
    np.testing.assert_allclose(r["err.y"], 0.75 - 5 / 12 * np.exp(-4 * r.t / 3), atol=1e-8)


def test_two_cut_signals_match_the_linear_equations(tmp_path):
    # a <-> b and c <-> d are loops, joined by a -> c and c -> a: no one signal opens both
    r = load(tmp_path, """\
        gflow: 1
        simulation: {stop: 0.5, solver: rk4, step: 0.05}
        blocks:
          u: {type: constant, value: 1.0}
          a: {type: sum, signs: "+++"}
          b: {type: gain, k: 0.5}
          c: {type: sum, signs: "++"}
          d: {type: gain, k: -0.25}
          e: {type: gain, k: 0.3}
        wires: [u.y -> a.u1, b.y -> a.u2, e.y -> a.u3, a.y -> b.u, a.y -> c.u1, d.y -> c.u2, c.y -> d.u,
                c.y -> e.u]
        """)
    (loop,) = r.plan.algebraic_loops
    assert len(loop.cut) == 2
    res = r.run()
    assert res.ok, res.error
    # a = 1 + 0.5 a + 0.3 c, c = a - 0.25 c
    M = np.array([[1 - 0.5, -0.3], [-1.0, 1 + 0.25]])
    a, c = np.linalg.solve(M, [1.0, 0.0])
    np.testing.assert_allclose(res["a.y"], a, atol=1e-9)
    np.testing.assert_allclose(res["c.y"], c, atol=1e-9)
    assert res.stats.loops[0].most == 1  # exact Jacobian


@pytest.mark.parametrize("pairs", [3, 15])  # 15: past the exhaustive search, the greedy cut
def test_the_cut_is_smallest_and_opens_every_cycle(pairs):
    # pairs of blocks feeding each other, joined in a ring: each pair needs one cut signal
    n = 2 * pairs
    edges = [e for i in range(pairs) for e in ((2 * i, 0, 2 * i + 1), (2 * i + 1, 0, 2 * i),
                                                 (2 * i + 1, 0, (2 * i + 2) % n))]
    (loop,) = order_blocks(range(n), edges, str, lambda i, j: f"{i}.y")
    assert len(loop.cut) == pairs and sorted(loop.blocks) == list(range(n))
    pos = {b: k for k, b in enumerate(loop.blocks)}
    for s, p, d in edges:  # every wire but the cut ones runs forward in the loop's order
        assert (s, p) in loop.cut or pos[s] < pos[d]


# --- nonlinear: a saturation on the loop ----------------------------------------------------

SAT_LOOP = """\
gflow: 1
simulation: {stop: 1.0, solver: rk4, step: 0.01}
blocks:
  ref: {type: ramp, slope: 10.0, initial: -5.0}
  err: {type: sum, signs: "+-"}
  k:   {type: gain, k: 2.0}
  sat: {type: saturation, lower: -1.0, upper: 1.0}
wires: [ref.y -> err.u1, err.y -> k.u, k.y -> sat.u, sat.y -> err.u2]
"""


def test_a_saturation_on_the_loop_against_the_hand_solution(tmp_path):
    r = load(tmp_path, SAT_LOOP).run()
    assert r.ok, r.error
    u = r["ref.y"]
    assert u.min() < -3 and u.max() > 3
    # e = u - sat(2 e): linear while |2 u / 3| <= 1 (e = u / 3), else e = u -+ 1
    e = np.where(np.abs(2 * u / 3) <= 1.0, u / 3, u - np.sign(u))
    np.testing.assert_allclose(r["err.y"], e, atol=1e-9)
    (loop,) = r.stats.loops
    assert loop.iterations > 0 and loop.most <= 5
    assert loop.evaluations > loop.solves  # differences: the saturation is not linear


# --- failures -----------------------------------------------------------------------------

def test_a_gain_of_minus_one_fed_back_is_singular_and_stops_the_run(tmp_path):
    r = gain_loop(tmp_path, k=-1.0).run()
    assert not r.ok and r.error.code == "E320"
    text = str(r.error)
    assert "err -> k -> err" in text and "k.y" in text
    assert r.error.t == 0.5  # the step: before it, v = 0 solves r(v) = 0 - u = 0
    assert "singular" in text and "residual |r| = 2" in text
    assert r.t[-1] < 0.5  # what was logged until then is kept


def test_a_loop_without_a_solution_stops_after_the_iterations(tmp_path):
    # e = u - sign(e) has no solution for |u| < 1
    r = load(tmp_path, """\
        gflow: 1
        simulation: {stop: 1.0, solver: rk4, step: 0.1}
        blocks:
          ref: {type: step, t_step: 0.3, final: 0.5}
          err: {type: sum, signs: "+-"}
          s:   {type: sign}
        wires: [ref.y -> err.u1, err.y -> s.u, s.y -> err.u2]
        """).run()
    assert not r.ok and r.error.code in ("E320", "E321"), r.error
    assert "err -> s -> err" in str(r.error) and "residual" in str(r.error)
    assert abs(r.error.t - 0.3) < 1e-9


def test_a_block_of_the_loop_that_gives_nan_is_named(tmp_path):
    # e = u - sqrt(e) / 2 has no real solution once u = -4: the square root of a negative number
    r = load(tmp_path, """\
        gflow: 1
        simulation: {stop: 1.0, solver: rk4, step: 0.1}
        blocks:
          ref: {type: step, t_step: 0.5, initial: 1.0, final: -4.0}
          err: {type: sum, signs: "+-"}
          r:   {type: math_function, function: sqrt}
          k:   {type: gain, k: 0.5}
          int: {type: integrator}
        wires: [ref.y -> err.u1, err.y -> r.u, r.y -> k.u, k.y -> err.u2, err.y -> int.u]
        """).run()
    assert not r.ok and r.error.code == "E310" and r.error.block == "r" and r.error.t == 0.5
    assert "became NaN" in str(r.error)


def test_a_loop_cut_at_a_vector_signal_is_refused():
    _, diags = diagnostics("""\
        gflow: 1
        blocks:
          ss: {type: state_space, a: [[-1, 0], [0, -1]], b: [[1, 0], [0, 1]], c: [[1, 0], [0, 1]],
               d: [[0.5, 0], [0, 0.2]]}
        wires: [ss.y -> ss.u]
        """)
    (e,) = diags
    assert e.code == "E202" and "ss.y carries a vector" in e.what and e.pos.line == 5  # the wire


# --- the settings -------------------------------------------------------------------------

def diagnostics(text: str, **overrides):
    sink = DiagnosticSink()
    d = load_diagram_text(textwrap.dedent(text), "d.yaml", sink)
    checked = check_diagram(d, sink, overrides=overrides)
    plan = build_plan(checked, sink) if checked is not None else None
    return plan, sink.items


def test_solve_is_the_default_and_the_summary_notes_the_loop(tmp_path):
    plan, diags = diagnostics(GAIN_LOOP.format(k=3.0, u=1.0, extra=""))
    assert diags == [] and plan.checked.settings.algebraic_loops == "solve"
    (loop,) = plan.algebraic_loops
    assert [plan.atoms[i].name for i in loop.blocks] == ["err", "k"] and loop.cut_names == ("k.y",)
    assert "algebraic loop err -> k -> err, cut at k.y" in plan.describe()
    summary = gain_loop(tmp_path).run().stats.summary()
    (note,) = [ln for ln in summary.splitlines() if "algebraic loop err" in ln]
    assert "err -> k -> err solved by Newton" in note and "iteration" in note


def test_warn_solves_and_warns(tmp_path):
    plan, diags = diagnostics(GAIN_LOOP.format(k=3.0, u=1.0, extra=", algebraic_loops: warn"))
    (w,) = diags
    assert (w.severity, w.code, w.pos.line) == ("warning", "W201", 9)
    assert "err -> k -> err" in w.what
    r = gain_loop(tmp_path, extra=", algebraic_loops: warn").run()
    assert r.ok and abs(r["err.y"][-1] - 0.5) < 1e-12


def test_error_keeps_todays_refusal(tmp_path):
    _, diags = diagnostics(GAIN_LOOP.format(k=3.0, u=1.0, extra=", algebraic_loops: error"))
    (e,) = diags
    assert e.code == "E201" and e.what == "algebraic loop: err -> k -> err"
    with pytest.raises(DiagramError):
        gain_loop(tmp_path, extra=", algebraic_loops: error")
    # and from the command line or the API, as the other settings
    _, diags = diagnostics(GAIN_LOOP.format(k=3.0, u=1.0, extra=""), algebraic_loops="error")
    assert [d.code for d in diags] == ["E201"]


def test_a_bad_value_of_the_setting_is_E123():
    _, diags = diagnostics(GAIN_LOOP.format(k=3.0, u=1.0, extra=", algebraic_loops: solv"))
    (e,) = diags
    assert e.code == "E123" and "algebraic_loops" in e.what and "did you mean 'solve'?" in e.fix


def test_with_another_mistake_a_loop_is_reported_only_under_error():
    text = GAIN_LOOP.format(k=3.0, u=1.0, extra="").replace("ref: {type: step,", "ref: {type: step, finall: 1,")
    _, diags = diagnostics(text)
    assert [d.code for d in diags] == ["E103"]
    _, diags = diagnostics(text, algebraic_loops="error")
    assert sorted(d.code for d in diags) == ["E103", "E201"]


# --- sampled blocks on a loop, batches, analyze, the command line -------------------------------

def test_a_hold_on_the_loop_closes_it_at_its_hits_and_opens_it_between(tmp_path):
    r = load(tmp_path, """\
        gflow: 1
        simulation: {stop: 1.0, solver: rk4, step: 0.01}
        blocks:
          ref:  {type: step, t_step: 0.55, final: 2.0}
          err:  {type: sum, signs: "+-"}
          k:    {type: gain, k: 3.0}
          hold: {type: zero_order_hold, sample_time: 0.1}
        wires: [ref.y -> err.u1, err.y -> k.u, k.y -> hold.u, hold.y -> err.u2]
        """).run()
    assert r.ok, r.error
    t, e = r.t, r["err.y"]
    between = (t >= 0.55 + 1e-9) & (t < 0.6 - 1e-9)  # the hold still has 0 from its last hit
    assert between.any() and np.allclose(e[between], 2.0, atol=1e-12)
    after = t >= 0.6 - 1e-9  # from the hit at 0.6 the loop is closed: e = u / (1 + k)
    np.testing.assert_allclose(e[after], 0.5, atol=1e-9)


def test_a_batch_solves_each_variants_loop(tmp_path):
    m = gain_loop(tmp_path)
    ks = [0.5, 1.0, 3.0, 10.0, -0.5]
    targets = resolve_targets(m.checked, ["k.k"])
    outs, reports = run_variants(m.checked, targets, list(enumerate({"k.k": k} for k in ks)), m.settings)
    assert [rep.batched for rep in reports] == [True]
    for k, o in zip(ks, outs):
        assert o.batched and not o.error
        u = np.where(o.result.t >= 0.5, 2.0, 0.0)
        np.testing.assert_allclose(o.result["err.y"], u / (1 + k), atol=1e-9)
    assert outs[0].result.stats.loops[0].most == 1  # the gains stacked in D: each variant's exact Jacobian
    # a swept input: the loop's values are alike (numbers) until the step, one per variant after it
    finals = [0.5, 1.0, 3.0]
    targets = resolve_targets(m.checked, ["ref.final"])
    outs, reports = run_variants(m.checked, targets, list(enumerate({"ref.final": f} for f in finals)), m.settings)
    assert [rep.batched for rep in reports] == [True]
    for f, o in zip(finals, outs):
        np.testing.assert_allclose(o.result["err.y"], np.where(o.result.t >= 0.5, f / 4, 0.0), atol=1e-9)
    sat = load(tmp_path, SAT_LOOP, "sat.yaml")
    gains = [0.5, 2.0, 8.0]
    targets = resolve_targets(sat.checked, ["k.k"])
    outs, reports = run_variants(sat.checked, targets, list(enumerate({"k.k": k} for k in gains)), sat.settings)
    assert [rep.batched for rep in reports] == [True]
    for k, o in zip(gains, outs):
        u = o.result["ref.y"]
        lin = u / (1 + k)
        e = np.where(np.abs(k * lin) <= 1.0, lin, u - np.sign(u))
        np.testing.assert_allclose(o.result["err.y"], e, atol=1e-9)


def test_a_singular_variant_fails_with_its_own_error_and_the_others_run(tmp_path):
    m = gain_loop(tmp_path)
    targets = resolve_targets(m.checked, ["k.k"])
    outs, _ = run_variants(m.checked, targets, list(enumerate({"k.k": k} for k in [2.0, -1.0])), m.settings)
    assert outs[0].result.ok and abs(outs[0].result["err.y"][-1] - 2.0 / 3.0) < 1e-9
    assert "E320" in outs[1].error


def test_analyze_linearizes_through_the_solved_loop_as_python_control(tmp_path):
    control = pytest.importorskip("control")
    m = load(tmp_path, """\
        gflow: 1
        simulation: {stop: 2.0}
        blocks:
          ref:   {type: step}
          err:   {type: sum, signs: "+-"}
          fb:    {type: sum, signs: "+-"}
          k:     {type: gain, k: 4.0}
          d:     {type: gain, k: 0.5}
          sat:   {type: saturation, lower: -10.0, upper: 10.0}
          plant: {type: transfer_function, num: [3.0], den: [1.0, 2.0, 1.0]}
        wires: [ref.y -> err.u1, plant.y -> err.u2, err.y -> fb.u1, d.y -> fb.u2, fb.y -> k.u,
                k.y -> sat.u, sat.y -> d.u, sat.y -> plant.u]
        """)
    assert len(m.plan.algebraic_loops) == 1  # fb -> k -> sat -> d -> fb, inside the plant's loop
    lin = linearize(m, "ref.y", "plant.y", loop_at="plant.y")
    P = control.tf([3.0], [1.0, 2.0, 1.0])
    inner = control.feedback(control.tf(4.0, 1), 0.5)  # 4 / (1 + 2)
    want = control.feedback(inner * P, 1)
    got = control.ss(lin.closed.A, lin.closed.B, lin.closed.C, lin.closed.D)
    L = control.ss(lin.loop.A, lin.loop.B, lin.loop.C, lin.loop.D)
    for s in (0.0, 0.3j, 1.0 + 2.0j, 7.0j):
        assert abs(control.evalfr(got, s) - control.evalfr(want, s)) < 1e-9
        assert abs(control.evalfr(L, s) - control.evalfr(inner * P, s)) < 1e-9


def test_gflow_run_on_the_example_gives_the_closed_form(tmp_path, capsys):
    out = tmp_path / "run.csv"
    assert main(["run", os.path.join(ROOT, "diagrams", "algebraic_loop.yaml"), "-o", str(out)]) == 0
    stdout = capsys.readouterr().out
    assert "algebraic loop err -> k -> err solved by Newton" in stdout
    with open(out, newline="") as f:
        rows = list(csv.reader(f))
    head = rows[0]
    data = np.array(rows[1:], dtype=float)
    t, u, e, y = (data[:, [h.split(" ")[0] for h in head].index(n)] for n in ("t", "ref.y", "err.y", "k.y"))
    k = 4.0
    assert u.max() == 2.0
    np.testing.assert_allclose(e, u / (1 + k), rtol=0, atol=1e-9)
    np.testing.assert_allclose(y, k * u / (1 + k), rtol=0, atol=1e-9)


def test_the_tolerance_is_met_at_every_logged_point(tmp_path):
    r = load(tmp_path, SAT_LOOP).run()
    e, s = r["err.y"], r["sat.y"]
    residual = np.abs(s - np.clip(2 * (r["ref.y"] - s), -1, 1))
    assert np.all(residual <= 10 * TOL * (1 + np.abs(s)))
    assert np.allclose(e, r["ref.y"] - s, rtol=0, atol=1e-15)


def test_the_generated_code_solves_the_loop_where_it_stands(tmp_path):
    m = gain_loop(tmp_path)
    code = m.system.source["signals"]
    assert "def L1(v):" in code and "= SOLVE(t, L1, " in code
    assert code.index("K0 output") < code.index("def L1(v):")  # after the loop's source
    with pytest.raises(DiagramError):
        api.check(os.path.join(ROOT, "diagrams", "invalid", "algebraic_loop.yaml"))
