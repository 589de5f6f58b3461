"""The execution plan: feedthrough order, algebraic loops (E201), state layout, rates; and the compiled hot path."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from gflow import api
from gflow.check import check_diagram
from gflow.compile import compile_plan
from gflow.errors import DiagnosticSink, DiagramError, Pos
from gflow.library import load_library
from gflow.loader import load_diagram_text
from gflow.plan import build_plan

load_library()
REFUSE = {"algebraic_loops": "error"}  # today's E201 (the default solves a loop: tests/test_algebraic.py)


def plan_of(text: str):
    d = load_diagram_text(textwrap.dedent(text), "d.yaml")
    return build_plan(check_diagram(d))


def loop_errors(text: str):
    sink = DiagnosticSink()
    d = load_diagram_text(textwrap.dedent(text), "d.yaml")
    checked = check_diagram(d, sink, overrides=REFUSE)
    assert checked is not None, "\n".join(map(str, sink.items))
    assert build_plan(checked, sink) is None
    return sink.items


def loop(closing: str) -> str:
    """ref -> err -> a -> b -> err, with block b of the given entry."""
    return f"""\
        gflow: 1
        blocks:
          ref: {{type: step}}
          err: {{type: sum, signs: "+-"}}
          a:   {{type: gain, k: 2.0}}
          b:   {closing}
        wires:
          - ref -> err.u1
          - err -> a
          - a -> b
          - b -> err.u2
        """


@pytest.mark.parametrize("closing", [
    "{type: gain, k: 1.0}", "{type: saturation, lower: -1, upper: 1}",
    "{type: transfer_function, num: [1.0, 2.0], den: [1.0, 3.0]}",  # biproper: feedthrough
    "{type: zero_order_hold, sample_time: 0.1}"])                     # at its hits it passes u through
def test_a_cycle_of_feedthrough_blocks_is_an_algebraic_loop(closing):
    (d,) = loop_errors(loop(closing))
    assert d.code == "E201"
    assert d.what == "algebraic loop: err -> a -> b -> err"
    assert (d.pos.line, d.pos.col) == (9, 5)  # the first wire of the cycle in the file
    for wire in ("err.y -> a.u (line 9)", "a.y -> b.u (line 10)", "b.y -> err.u2 (line 11)"):
        assert wire in d.fix
    assert "direct feedthrough" in d.why


@pytest.mark.parametrize("closing", [
    "{type: integrator}", "{type: unit_delay, sample_time: 0.1}",
    "{type: transfer_function, num: [1.0], den: [1.0, 3.0]}"])  # strictly proper
def test_a_block_without_feedthrough_breaks_the_loop(closing):
    plan = plan_of(loop(closing))
    names = [plan.atoms[i].name for i in plan.order]
    # b's output does not depend on its input, so it is evaluated before err
    assert names.index("b") < names.index("err") < names.index("a")


def test_a_block_wired_to_itself_is_a_loop():
    (d,) = loop_errors("""\
        gflow: 1
        blocks:
          g: {type: gain, k: 0.5}
        wires:
          - g -> g
        """)
    assert d.code == "E201" and d.what == "algebraic loop: g -> g"


def test_every_separate_loop_is_reported():
    errs = loop_errors("""\
        gflow: 1
        blocks:
          a: {type: gain, k: 0.5}
          b: {type: gain, k: 0.5}
          c: {type: sum}
          d: {type: gain, k: 1.0}
          one: {type: constant, value: 1.0}
        wires:
          - a -> b
          - b -> a
          - one -> c.u1
          - d -> c.u2
          - c -> d
        """)
    assert sorted(d.what for d in errs) == ["algebraic loop: a -> b -> a", "algebraic loop: c -> d -> c"]


def test_a_loop_through_a_subsystem_names_the_inner_blocks(tmp_path):
    (tmp_path / "inner.yaml").write_text(textwrap.dedent("""\
        gflow: 1
        blocks:
          i: {type: inport}
          k: {type: gain, k: 2.0}
          o: {type: outport}
        wires:
          - i -> k
          - k -> o
        """))
    (tmp_path / "top.yaml").write_text(textwrap.dedent("""\
        gflow: 1
        blocks:
          ref: {type: step}
          err: {type: sum, signs: "+-"}
          sub: {type: subsystem, diagram: inner.yaml}
        wires:
          - ref -> err.u1
          - err -> sub.i
          - sub.o -> err.u2
        """))
    with pytest.raises(DiagramError) as e:
        api.check(str(tmp_path / "top.yaml"), settings=REFUSE)
    (d,) = e.value.errors
    assert d.code == "E201" and d.what == "algebraic loop: err -> sub/k -> err"


MIXED = """\
gflow: 1
blocks:
  ref:  {type: step}
  err:  {type: sum, signs: "+-"}
  ctl:  {type: transfer_function, num: [1.0, 1.0], den: [1.0, 10.0]}
  hold: {type: zero_order_hold, sample_time: 0.01}
  dly:  {type: unit_delay, sample_time: 0.005, offset: 0.001}
  fast: {type: unit_delay, sample_time: 0.005, offset: 0.001}
  rl:   {type: rate_limiter, rising: 1.0, falling: -1.0}
  pl:   {type: transfer_function, num: [1.0], den: [1.0, 2.0, 1.0]}
wires:
  - ref -> err.u1
  - pl -> err.u2
  - err -> ctl
  - ctl -> hold
  - hold -> dly
  - dly -> fast
  - fast -> rl
  - rl -> pl
"""


def test_state_layout_and_rates():
    plan = plan_of(MIXED)
    names = [a.name for a in plan.atoms]
    x = {names[i]: s for i, s in plan.x_slices.items()}
    z = {names[i]: s for i, s in plan.z_slices.items()}
    assert x == {"ctl": (0, 1), "pl": (1, 3)} and plan.n_x == 3   # one flat continuous vector
    assert set(z) >= {"dly", "fast"} and plan.n_z == sum(b - a for a, b in z.values())
    assert plan.rates == [(0.005, 0.001), (0.01, 0.0)]           # fastest first, offsets kept apart
    rate_names = {r: sorted(names[i] for i in blocks) for r, blocks in plan.rate_blocks.items()}
    assert rate_names == {(0.005, 0.001): ["dly", "fast"], (0.01, 0.0): ["hold"]}
    assert [names[i] for i in plan.major] == ["rl"]
    assert plan.kind(names.index("pl")) == "continuous" and plan.kind(names.index("hold")) == "discrete"


def test_order_respects_feedthrough_and_keeps_the_file_order_otherwise():
    plan = plan_of(MIXED)
    names = [plan.atoms[i].name for i in plan.order]
    assert sorted(names) == sorted(a.name for a in plan.atoms)
    pos = {n: k for k, n in enumerate(names)}
    for src, dst in (("ref", "err"), ("pl", "err"), ("err", "ctl"), ("ctl", "hold")):
        assert pos[src] < pos[dst]
    assert names[:2] == ["ref", "dly"]  # ready from the start, in file order


def test_the_graph_has_every_wire():
    plan = plan_of(MIXED)
    assert plan.graph.number_of_edges() == 8 and plan.graph.number_of_nodes() == 8


def test_describe_lists_the_order_states_and_rates():
    text = plan_of(MIXED).describe()
    assert "8 blocks, 3 continuous states" in text
    assert "rates: 0.005 s (offset 0.001), 0.01 s" in text
    assert "pl (transfer_function): x[1:3], continuous, no feedthrough" in text


def test_compiled_rhs_matches_the_state_space_by_hand():
    plan = plan_of("""\
        gflow: 1
        blocks:
          ref: {type: constant, value: 2.0}
          err: {type: sum, signs: "+-"}
          k:   {type: gain, k: 3.0}
          pl:  {type: transfer_function, num: [1.0], den: [1.0, 2.0, 5.0]}
        wires:
          - ref -> err.u1
          - pl -> err.u2
          - err -> k
          - k -> pl
        """)
    sys = compile_plan(plan)
    x = np.array([0.3, -0.7])  # companion form: x1' = x2, x2' = u - 5 x1 - 2 x2, y = x1
    u = 3.0 * (2.0 - x[0])
    np.testing.assert_allclose(sys.rhs(0.0, x), [x[1], u - 5.0 * x[0] - 2.0 * x[1]])
    # the hot path is straight-line code generated from the plan's indices only
    code = sys.source["rhs"]
    assert "for " not in code and "while " not in code and "[" not in code.split("dx = ")[0].replace("x[", "")



# --- E201 together with the other mistakes: the loop check runs on the valid part of the diagram ---

def all_errors(text: str, path="d.yaml"):
    """Every error of loading, checking and (when the check passes) planning, as `gflow check` gives them."""
    sink = DiagnosticSink()
    d = load_diagram_text(textwrap.dedent(text), path, sink)
    checked = check_diagram(d, sink, overrides=REFUSE)
    if checked is not None:
        build_plan(checked, sink)
    return sorted((x for x in sink.items if x.severity == "error"), key=lambda x: x.sort_key())


GAIN_LOOP = textwrap.dedent(loop("{type: gain, k: 1.0}"))


def test_a_loop_is_reported_with_an_unrelated_mistake_as_it_is_alone():
    (alone,) = all_errors(GAIN_LOOP)
    errs = all_errors(GAIN_LOOP.replace("ref: {type: step}", "ref: {type: step, finall: 1.0}"))
    assert [d.code for d in errs] == ["E103", "E201"]
    assert errs[1] == alone  # the same message, position and wires, one run earlier


@pytest.mark.parametrize("edit, code", [
    (("gflow: 1\n", ""), "E101"),                                         # the loader's: no format version
    (("wires:\n", "  c:   {type: constant, value: [1, x]}\nwires:\n"), "E106"),  # another block's value
    (("ref: {type: step}", "ref: {type: stpe}"), "E102"),                  # the loop's source: unknown type
    (("  - ref -> err.u1\n", "  - ref -> err.u1\n  - ref -> nowhere.u\n"), "E110"),  # a wire off the loop
    (("  - b -> err.u2\n", "  - b -> err.u2\nlog: [a.z]\n"), "E114"),      # a log entry
])
def test_a_loop_is_reported_with_mistakes_of_every_stage(edit, code):
    old, new = edit
    assert old in GAIN_LOOP
    errs = all_errors(GAIN_LOOP.replace(old, new, 1))
    assert sorted(d.code for d in errs) == sorted([code, "E201"]), "\n".join(map(str, errs))


def test_a_broken_block_whose_type_fixes_its_feedthrough_still_closes_the_loop():
    # saturation passes u through whatever its limits: lower > upper (E107) cannot open the loop
    errs = all_errors(loop("{type: saturation, lower: 1, upper: -1}"))
    assert [d.code for d in errs] == ["E107", "E201"]
    assert errs[1].what == "algebraic loop: err -> a -> b -> err"
    assert "b.y -> err.u2 (line 11)" in errs[1].fix
    # gain's feedthrough does not depend on k either: the loop is there whatever k will be
    assert [d.code for d in all_errors(loop("{type: gain}"))] == ["E105", "E201"]


@pytest.mark.parametrize("closing, code", [
    ("{type: transfer_function, num: [1.0], den: [fast, 3.0]}", "E106"),  # feedthrough from num/den: unknown
    ("{type: pid, kp: fast}", "E106"),                                     # from kp, which is unreadable
    ("{type: pid, ki: 1.0, n: -1.0}", "E106"),                             # kp readable, but the block is not
    ("{type: gian, k: 1.0}", "E102")])                                     # an unknown type
def test_a_block_whose_feedthrough_is_unknown_does_not_close_a_loop(closing, code):
    assert [d.code for d in all_errors(loop(closing))] == [code]


def test_an_input_with_two_wires_does_not_close_a_loop():
    # b.u is wired from a (closing err -> a -> b -> err) and from ref: which one stays is the user's choice
    assert [d.code for d in all_errors(GAIN_LOOP + "  - ref -> b.u\n")] == ["E112"]


def test_a_wire_that_does_not_resolve_does_not_close_a_loop():
    assert [d.code for d in all_errors(GAIN_LOOP.replace("- b -> err.u2", "- b.z -> err.u2"))] == ["E104"]


def test_a_loop_is_reported_once_by_the_api_and_by_the_checker_alone(tmp_path):
    text = GAIN_LOOP.replace("ref: {type: step}", "ref: {type: stpe}")
    (tmp_path / "d.yaml").write_text(text)
    for run in (lambda: check_diagram(load_diagram_text(text, "d.yaml"), overrides=REFUSE),  # no sink: raises
                lambda: api.check(str(tmp_path / "d.yaml"), settings=REFUSE)):  # check, then no plan
        with pytest.raises(DiagramError) as e:
            run()
        assert [d.code for d in e.value.errors] == ["E102", "E201"]


def test_a_loop_inside_a_subsystem_is_reported_with_a_mistake_of_the_top(tmp_path):
    (tmp_path / "inner.yaml").write_text(textwrap.dedent("""\
        gflow: 1
        blocks:
          i: {type: inport}
          s: {type: sum}
          k: {type: gain, k: 2.0}
          o: {type: outport}
        wires:
          - i -> s.u1
          - k -> s.u2
          - s -> k
          - k -> o
        """))
    (tmp_path / "top.yaml").write_text(textwrap.dedent("""\
        gflow: 1
        simulation: {solver: rk99}
        blocks:
          ref: {type: step}
          sub: {type: subsystem, diagram: inner.yaml}
        wires:
          - ref -> sub.i
        """))
    with pytest.raises(DiagramError) as e:
        api.check(str(tmp_path / "top.yaml"), settings=REFUSE)
    by_code = {d.code: d for d in e.value.errors}
    assert sorted(by_code) == ["E120", "E201"] and len(e.value.errors) == 2
    assert by_code["E201"].what == "algebraic loop: sub/s -> sub/k -> sub/s"
    assert by_code["E201"].pos == Pos(str(tmp_path / "inner.yaml"), 9, 5)  # the first wire of the cycle


def test_separate_loops_are_each_reported_once_with_another_mistake():
    errs = all_errors("""\
        gflow: 1
        blocks:
          a: {type: gain, k: 0.5}
          b: {type: gain, k: 0.5}
          c: {type: sum}
          d: {type: gain, k: 1.0, kk: 2}
          one: {type: constant, value: 1.0}
        wires:
          - a -> b
          - b -> a
          - one -> c.u1
          - d -> c.u2
          - c -> d
        """)
    assert [d.code for d in errs] == ["E103", "E201", "E201"]
    assert [d.what for d in errs[1:]] == ["algebraic loop: a -> b -> a", "algebraic loop: c -> d -> c"]
