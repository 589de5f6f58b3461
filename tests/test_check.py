"""The checker: every semantic mistake reported at once with position and did-you-mean; flattening of subsystems."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

import gflow
from gflow import api
from gflow.check import check_diagram
from gflow.errors import DiagnosticSink, DiagramError
from gflow.library import load_library
from gflow.loader import load_diagram_text
from gflow.settings import SimSettings, replace_settings

load_library()


def diagnose(text: str, overrides=None, sets=None, path="d.yaml"):
    """Every diagnostic of a diagram text (loader and checker), sorted."""
    sink = DiagnosticSink()
    d = load_diagram_text(textwrap.dedent(text), path, sink)
    if sets:
        api.apply_sets(d, sets, sink)
    checked = check_diagram(d, sink, overrides=overrides or {})
    return checked, sorted(sink.items, key=lambda x: x.sort_key())


def errors(text: str, **kw):
    return [d for d in diagnose(text, **kw)[1] if d.severity == "error"]


def one(text: str, **kw):
    errs = errors(text, **kw)
    assert len(errs) == 1, "\n".join(map(str, errs))
    return errs[0]


def at(d):
    return d.pos.line, d.pos.col


def where(text: str, line: int, token: str, after: str = "") -> tuple[int, int]:
    """(line, 1-based column) of token in that line of text (after `after`), found by plain search."""
    src = textwrap.dedent(text).splitlines()[line - 1]
    return line, src.index(token, src.index(after) + len(after) if after else 0) + 1


LOOP = """\
gflow: 1
simulation: {stop: 1.0, solver: rk4, step: 0.01}
blocks:
  ref:  {type: step}
  err:  {type: sum, signs: "+-"}
  pid:  {type: gain, k: 2.0}
  sat:  {type: saturation, lower: -1.0, upper: 1.0}
  beam: {type: transfer_function, num: [1.0], den: [1.0, 1.0]}
wires:
  - ref.y -> err.u1
  - beam.y -> err.u2
  - err.y -> pid.u
  - pid.y -> sat.u
  - sat.y -> beam.u
"""


def edit(old: str, new: str, text: str = LOOP) -> str:
    assert old in text
    return text.replace(old, new)


def test_a_correct_diagram_has_no_diagnostics():
    checked, diags = diagnose(LOOP)
    assert diags == []
    assert checked.names == ["ref", "err", "pid", "sat", "beam"]
    assert checked.log == ["ref.y", "err.y", "pid.y", "sat.y", "beam.y"]  # default: every output


def test_unknown_block_type_with_did_you_mean():
    text = edit("type: gain,", "type: gian,")
    d = one(text)
    assert d.code == "E102" and at(d) == where(text, 6, "gian")
    assert d.fix == "did you mean 'gain'?"


def test_unknown_parameter_points_at_its_key():
    text = edit("k: 2.0}", "k: 2.0, kd: 0.1}")
    d = one(text)
    assert d.code == "E103" and at(d) == where(text, 6, "kd")
    assert d.fix == "did you mean 'k'?"
    assert "gain has parameters: k" in d.why


def test_missing_parameter_points_at_the_block():
    text = edit("{type: gain, k: 2.0}", "{type: gain}")
    d = one(text)
    assert d.code == "E105" and at(d) == where(text, 6, "pid") and "'k'" in d.what


@pytest.mark.parametrize("value, words", [("fast", "expected a number, got the text 'fast'"),
                                          ("[1, 2]", "expected a number, got a list of 2 items"),
                                          ("true", "got the boolean true")])
def test_wrong_parameter_type_points_at_the_value(value, words):
    text = edit("k: 2.0}", f"k: {value}}}")
    d = one(text)
    assert d.code == "E106" and at(d) == where(text, 6, value)
    assert words in d.what


def test_float_written_like_1e_4_is_a_float():
    checked, diags = diagnose(edit("k: 2.0}", "k: 1e-4}"))
    assert diags == []
    assert checked.atoms[2].info.params.k == 1e-4


def test_negative_sample_time_is_a_bad_value():
    d = one(edit("pid:  {type: gain, k: 2.0}", "pid:  {type: unit_delay, sample_time: -0.01}"))
    assert d.code == "E106" and "must be > 0; got -0.01" in d.what


def test_improper_transfer_function():
    text = edit("num: [1.0], den: [1.0, 1.0]", "num: [1.0, 2.0, 3.0], den: [1.0, 1.0]")
    d = one(text)
    assert d.code == "E107" and "improper" in d.what and at(d) == where(text, 8, "[", "den:")


def test_unknown_port_points_at_the_port_and_shows_the_wire():
    text = edit("pid.y -> sat.u", "pid.y -> sat.in")
    d = one(text)
    assert d.code == "E104" and at(d) == where(text, 13, "in", "sat.")  # the port, not the block
    assert d.what == "unknown port 'in' on block 'sat' (saturation)"
    assert d.why == "saturation has inputs: u"
    assert d.fix == "write 'sat.u' in the wire 'pid.y -> sat.in'"


def test_unknown_output_port_with_did_you_mean():
    text = edit("err.y -> pid.u", "err.yy -> pid.u")
    d = one(text)
    assert d.code == "E104" and at(d) == where(text, 12, "yy") and "write 'err.y'" in d.fix


def test_port_given_two_wires():
    text = LOOP + "  - ref.y -> pid.u\n"
    d = one(text)
    assert d.code == "E112" and at(d) == where(text, 15, "pid") and "first one is at line 12" in d.why


def test_unconnected_input():
    text = edit("  - beam.y -> err.u2\n", "")
    d = one(text)
    assert d.code == "E113" and at(d) == where(text, 5, "err") and "'err.u2'" in d.what


def test_wire_to_a_block_that_does_not_exist_suggests_the_close_name():
    text = edit("sat.y -> beam.u", "sat.y -> bean.u")
    d = one(text)
    assert d.code == "E110" and at(d) == where(text, 14, "bean")
    assert d.fix == "did you mean 'beam'?"


def test_duplicate_block_name():
    text = edit("  beam:", "  pid:  {type: gain, k: 3.0}\n  beam:")
    d = one(text)
    assert d.code == "E108" and at(d) == where(text, 8, "pid")


def test_shorthand_for_a_block_with_several_inputs_needs_the_port():
    d = one(edit("ref.y -> err.u1", "ref -> err"))
    assert d.code == "E111" and "needs a port" in d.what and d.fix == "write 'err.u1' (or u2)"


def test_shorthand_is_fine_for_one_port():
    _, diags = diagnose(edit("pid.y -> sat.u", "pid -> sat"))
    assert diags == []


def test_unknown_solver_and_setting():
    text = edit("solver: rk4", "solver: rk54")
    d = one(text)
    assert d.code == "E120" and d.fix == "did you mean 'rk45'?" and at(d) == where(text, 2, "rk54")
    text = edit("step: 0.01", "step: 0.01, output_stp: 0.1")
    d = one(text)
    assert d.code == "E121" and d.fix == "did you mean 'output_step'?" and at(d) == where(text, 2, "output_stp")


@pytest.mark.parametrize("setting", ["rtol: 1e-6", "atol: 1e-9", "min_step: 1e-6", "max_step: 0.1"])
def test_adaptive_setting_with_a_fixed_step_solver(setting):
    text = edit("step: 0.01}", f"step: 0.01, {setting}}}")
    d = one(text)
    assert d.code == "E122" and at(d) == where(text, 2, setting.split(":")[0])  # the key
    assert "fixed-step solver 'rk4'" in d.what


def test_adaptive_setting_of_the_file_only_warns_when_the_solver_comes_from_the_command_line():
    text = edit("solver: rk4, step: 0.01", "solver: rk45, rtol: 1e-6")
    checked, diags = diagnose(text, overrides={"solver": "euler", "step": 0.01})
    assert [(d.code, d.severity) for d in diags] == [("W122", "warning")]
    assert checked.settings.solver == "euler"
    d = one(LOOP, overrides={"rtol": 1e-6})  # the command line asks for a setting rk4 ignores
    assert d.code == "E122" and str(d.pos) == "<command line>"


@pytest.mark.parametrize("old, new, words", [
    ("step: 0.01", "step: -0.01", "'step' must be > 0"), ("step: 0.01", "step: soon", "expected a number"),
    ("stop: 1.0", "stop: 0", "'stop' must be > 0"), ("stop: 1.0", "stop: 1.0, start: 2.0", "not after start"),
    ("step: 0.01", "step: .nan", "finite")])
def test_bad_setting_values(old, new, words):
    d = one(edit(old, new))
    assert d.code == "E123" and words in d.what


def test_min_step_above_max_step():
    d = one(edit("solver: rk4, step: 0.01", "solver: rk45, min_step: 0.1, max_step: 0.01"))
    assert d.code == "E123" and "larger than max_step" in d.what


def test_settings_are_converted_and_overridden():
    checked, _ = diagnose(edit("step: 0.01", "step: 1e-4"), overrides={"stop": 3.0})
    s = checked.settings
    assert (s.solver, s.step, s.stop) == ("rk4", 1e-4, 3.0)


def test_algebraic_loop_is_the_plans_to_report_unless_the_check_finds_other_mistakes():
    looped = edit("den: [1.0, 1.0]", "den: [1.0]")  # beam passes u straight through: err -> pid -> sat -> beam
    checked, diags = diagnose(looped)
    assert diags == [] and checked is not None  # the plan reports it: see test_plan for E201
    # with another mistake no plan is built, so the checker reports the loop itself, in the same run
    checked, diags = diagnose(looped + "log: [bean.y]\n", overrides={"algebraic_loops": "error"})
    assert checked is None and [(d.code, d.pos.line) for d in diags] == [("E201", 11), ("E114", 15)]
    assert diags[0].what == "algebraic loop: err -> pid -> sat -> beam -> err"


def test_every_mistake_is_reported_at_once_and_sorted():
    text = edit("k: 2.0}", "k: fast}", edit("solver: rk4", "solver: rk99", edit(
        "pid.y -> sat.u", "pid.y -> sat.in", edit("type: step", "type: stepp"))))
    errs = errors(text + "log: [bean.y]\n")
    assert [d.code for d in errs] == ["E120", "E102", "E106", "E104", "E114"]
    assert [d.pos.line for d in errs] == [2, 4, 6, 13, 15]
    with pytest.raises(DiagramError) as e:
        check_diagram(load_diagram_text(textwrap.dedent(text + "log: [bean.y]\n"), "d.yaml"))
    assert len(e.value.errors) == 5
    assert str(e.value).splitlines()[-1] == "5 errors"


def test_ports_of_a_block_with_bad_parameters_are_still_checked():
    errs = errors(edit("lower: -1.0, upper: 1.0", "lower: 1.0, upper: -1.0", edit("pid.y -> sat.u", "pid.y -> sat.in")))
    assert [d.code for d in errs] == ["E107", "E104"]


# --- logging ------------------------------------------------------------------------------

def test_log_entry_that_does_not_exist():
    text = LOOP + "log: [ref.y, beam.x]\n"
    d = one(text)
    assert d.code == "E114" and at(d) == where(text, 15, "x", "beam.")  # the port
    assert d.fix == "write 'beam.y'"
    text = LOOP + "log: [ref.y, bem.y]\n"
    d = one(text)
    assert d.code == "E114" and at(d) == where(text, 15, "bem") and d.fix == "did you mean 'beam'?"


def test_log_an_input_logs_the_signal_wired_to_it():
    checked, diags = diagnose(LOOP + "log: [sat.u, beam]\n")
    assert diags == []
    assert checked.log == ["sat.u", "beam.y"]
    assert checked.signals["sat.u"] == checked.signals["pid.y"]


def test_log_is_checked_even_when_other_parts_have_mistakes():
    errs = errors(edit("k: 2.0}", "k: fast}") + "log: [nothing.y]\n")
    assert [d.code for d in errs] == ["E106", "E114"]


# --- --set ------------------------------------------------------------------------------

def test_set_changes_a_parameter():
    checked, diags = diagnose(LOOP, sets={"pid.k": "1e-3"})
    assert diags == [] and checked.atoms[2].info.params.k == 1e-3


@pytest.mark.parametrize("key, code, words", [
    ("pdi.k", "E115", "no block 'pdi'"), ("pid.kk", "E103", "unknown parameter 'kk'"),
    ("pid", "E115", "block.param=value")])
def test_set_on_something_that_does_not_exist(key, code, words):
    d = one(LOOP, sets={key: 3.0})
    assert d.code == code and words in d.what and str(d.pos) == "<command line>"
    if key == "pdi.k":
        assert d.fix == "did you mean 'pid'?"


def test_replace_settings_checks_like_the_file():
    s = replace_settings(SimSettings(solver="rk4", step=0.01), stop=2.0)
    assert (s.stop, s.solver, s.step) == (2.0, "rk4", 0.01)
    with pytest.raises(DiagramError) as e:
        replace_settings(SimSettings(), solver="rk99", step=-1)
    assert [d.code for d in e.value.errors] == ["E120", "E123"]


# --- subsystems ----------------------------------------------------------------------------

CTRL = """\
gflow: 1
blocks:
  e:   {type: inport}
  pid: {type: gain, k: 2.0}
  u:   {type: outport}
wires:
  - e -> pid
  - pid -> u
"""

NESTED = """\
gflow: 1
blocks:
  x:     {type: inport}
  inner: {type: subsystem, diagram: ctrl.yaml}
  y:     {type: outport}
wires:
  - x -> inner.e
  - inner.u -> y
"""

TOP = """\
gflow: 1
simulation: {stop: 1.0, solver: rk4, step: 0.01}
blocks:
  ref:   {type: step}
  c1:    {type: subsystem, diagram: ctrl.yaml}
  c2:    {type: subsystem, diagram: nested.yaml}
  plant: {type: transfer_function, num: [1.0], den: [1.0, 0.0]}
  out:   {type: outport}
wires:
  - ref -> c1.e
  - c1.u -> c2.x
  - c2.y -> plant
  - plant -> out
log: [c1/pid.y, c1.u, c2/inner/pid.y, c2.y, out, plant]
"""


@pytest.fixture
def subsystem_files(tmp_path):
    (tmp_path / "ctrl.yaml").write_text(CTRL)
    (tmp_path / "nested.yaml").write_text(NESTED)
    (tmp_path / "top.yaml").write_text(TOP)
    return tmp_path


def test_subsystems_are_flattened_through_nested_levels(subsystem_files):
    _, checked, plan = api.check(str(subsystem_files / "top.yaml"))
    assert checked.names == ["ref", "c1/pid", "c2/inner/pid", "plant", "out"]
    drivers = {a.info.name: [checked.atoms[d[0]].info.name for d in a.drivers] for a in checked.atoms}
    assert drivers == {"ref": [], "c1/pid": ["ref"], "c2/inner/pid": ["c1/pid"], "plant": ["c2/inner/pid"],
                       "out": ["plant"]}
    assert checked.log == ["c1/pid.y", "c1.u", "c2/inner/pid.y", "c2.y", "out", "plant.y"]


def test_subsystem_signals_and_a_top_level_outport_are_logged(subsystem_files):
    r = gflow.load(str(subsystem_files / "top.yaml")).run()
    assert r.ok
    np.testing.assert_allclose(r["c1/pid.y"], 2.0)
    np.testing.assert_allclose(r["c1.u"], 2.0)
    np.testing.assert_allclose(r["c2.y"], 4.0)
    np.testing.assert_allclose(r["out"], r["plant.y"])
    np.testing.assert_allclose(r["out"], 4.0 * r.t, atol=1e-12)  # the integral of 4


def test_set_reaches_into_a_subsystem(subsystem_files):
    r = gflow.load(str(subsystem_files / "top.yaml"), set={"c2/inner/pid.k": 3.0}).run()
    np.testing.assert_allclose(r["c2.y"], 6.0)
    np.testing.assert_allclose(r["c1.u"], 2.0)  # the other copy of ctrl.yaml is untouched


def test_mistakes_inside_a_subsystem_name_its_file_and_the_instance(subsystem_files):
    (subsystem_files / "ctrl.yaml").write_text(CTRL.replace("e -> pid", "e -> pdi"))
    with pytest.raises(DiagramError) as e:
        api.check(str(subsystem_files / "top.yaml"))
    diags = e.value.errors
    assert {d.pos.file for d in diags} == {str(subsystem_files / "ctrl.yaml")}
    assert {d.code for d in diags} == {"E110"}
    assert len(diags) == 1  # the file is used twice, the identical message shown once


def test_unknown_subsystem_port_lists_its_inports(subsystem_files):
    (subsystem_files / "top.yaml").write_text(TOP.replace("ref -> c1.e", "ref -> c1.err"))
    with pytest.raises(DiagramError) as e:
        api.check(str(subsystem_files / "top.yaml"))
    (d,) = e.value.errors
    assert d.code == "E104" and d.why == "subsystem has inputs: e" and d.fix.startswith("write 'c1.e'")


def test_unconnected_subsystem_port(subsystem_files):
    (subsystem_files / "top.yaml").write_text(TOP.replace("  - c1.u -> c2.x\n", ""))
    with pytest.raises(DiagramError) as e:
        api.check(str(subsystem_files / "top.yaml"))
    (d,) = e.value.errors
    assert d.code == "E113" and "'c2.x'" in d.what


def test_log_inside_a_subsystem_that_does_not_exist(subsystem_files):
    (subsystem_files / "top.yaml").write_text(TOP.replace("c2/inner/pid.y", "c2/iner/pid.y"))
    with pytest.raises(DiagramError) as e:
        api.check(str(subsystem_files / "top.yaml"))
    (d,) = e.value.errors
    assert d.code == "E114" and "no block 'iner' in subsystem 'c2'" in d.what and d.fix == "did you mean 'inner'?"


def test_top_level_inport_is_a_source():
    checked, diags = diagnose("""\
        gflow: 1
        blocks:
          x: {type: inport, value: 2.5}
          g: {type: gain, k: 2.0}
          y: {type: outport}
        wires:
          - x -> g
          - g -> y
        log: [y]
        """)
    assert diags == [] and checked.log == ["y"]


def test_a_hardware_entry_is_checked_also_when_simulating():
    text = edit("pid:  {type: gain, k: 2.0}", "pid:  {type: gain, k: 2.0, hardware: {type: gain, kk: 2.0}}")
    errs = errors(text)
    assert [d.code for d in errs] == ["E105", "E103"]
    assert "block 'pid (hardware)'" in errs[1].what and at(errs[1]) == where(text, 6, "kk")
    hardware = "pid:  {type: gain, k: 2.0, hardware: {type: gain, k: 5.0}}"
    checked, _ = diagnose(edit("pid:  {type: gain, k: 2.0}", hardware))
    assert checked.atoms[2].info.params.k == 2.0  # the simulation uses the block itself


def test_the_hardware_target_uses_the_hardware_entry():
    text = edit("pid:  {type: gain, k: 2.0}", "pid:  {type: gain, k: 2.0, hardware: {type: gain, k: 5.0}}")
    checked = check_diagram(load_diagram_text(textwrap.dedent(text), "d.yaml"), target="hardware")
    assert checked.atoms[2].info.params.k == 5.0


@pytest.mark.parametrize("word,choices,want", [
    ("rk54", ["euler", "heun", "rk4", "rk23", "rk45"], "rk45"),        # a swap is one edit, as a slip is
    ("motr", ["ref", "motor", "meas"], "motor"),
    ("transfer_fuction", ["transfer_function", "state_space"], "transfer_function"),
    ("Gain", ["gain", "sum"], "gain"),
    ("u3", ["u1", "u2"], None),                                        # two equally near: no guess
    ("xyz", ["kp", "ki"], None),
])
def test_did_you_mean_takes_the_fewest_edits_and_does_not_guess_between_equals(word, choices, want):
    from gflow.errors import closest
    assert closest(word, choices) == want
