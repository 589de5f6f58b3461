"""The YAML loader: diagram files to the model, with 1-based positions, safe loading and subsystem files."""

from __future__ import annotations

import textwrap

import pytest

from gflow.errors import DiagnosticSink, DiagramError
from gflow.loader import INVALID, load_diagram, load_diagram_text


def load_text(text: str, path: str = "d.yaml"):
    """(diagram, diagnostics) of a diagram text, without raising."""
    sink = DiagnosticSink()
    d = load_diagram_text(textwrap.dedent(text), path, sink)
    return d, sink.items


def codes(diags):
    return [d.code for d in diags]


def write(tmp_path, name: str, text: str):
    p = tmp_path / name
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(textwrap.dedent(text))
    return p


MINIMAL = """\
gflow: 1
name: demo
simulation: {stop: 2.0, solver: rk4, step: 1e-4}
blocks:
  ref:  {type: step, final: 1.0, t_step: 0.5}
  gain: {type: gain, k: 2.0, doc: a gain}
wires:
  - ref.y -> gain.u
log: [gain.y]
"""


def test_minimal_diagram_is_read_with_positions_of_names_types_and_values():
    d, diags = load_text(MINIMAL)
    assert diags == []
    assert d.name == "demo" and list(d.blocks) == ["ref", "gain"]
    ref = d.blocks["ref"]
    assert ref.type == "step"
    assert (ref.pos.line, ref.pos.col) == (5, 3)          # the name
    assert (ref.type_pos.line, ref.type_pos.col) == (5, 16)  # the type's value
    assert ref.params["t_step"].value == 0.5
    assert (ref.params["t_step"].pos.line, ref.params["t_step"].pos.col) == (5, 42)
    assert (ref.params["t_step"].key_pos.line, ref.params["t_step"].key_pos.col) == (5, 34)
    assert d.blocks["gain"].doc == "a gain" and "doc" not in d.blocks["gain"].params
    assert d.simulation["step"].value == "1e-4"  # PyYAML reads 1e-4 as text; the declared type converts it
    assert [str(r) for r in d.log] == ["gain.y"]


def test_wire_ends_point_at_their_block_names():
    d, _ = load_text("""\
        gflow: 1
        blocks: {}
        wires:
          - pid.y -> sat.in
          - "err.y   ->   pid.u"
          - src -> a.u, b.u
        """)
    (w1, w2, w3, w4) = d.wires
    assert (w1.src.block, w1.src.port, w1.src.pos.col) == ("pid", "y", 5)
    assert (w1.dst.block, w1.dst.port, w1.dst.pos.col) == ("sat", "in", 14)
    assert w1.pos.line == 4 and w1.text == "pid.y -> sat.in"
    assert (w2.src.pos.col, w2.dst.pos.col) == (6, 19)  # inside the quotes
    assert (w3.src.port, w3.dst.block, w3.dst.pos.col) == (None, "a", 12)  # the shorthand: no port
    assert (w4.dst.block, w4.dst.pos.col) == ("b", 17)  # one source, two destinations


@pytest.mark.parametrize("wire, col", [
    ("a.y -> b.u.v", 12), ("a y -> b.u", 5), ("a.y -> 3b.u", 12), ("a.y -> b. u", 12)])
def test_malformed_wire_ends_are_reported_where_they_are(wire, col):
    _, diags = load_text(f"gflow: 1\nblocks: {{}}\nwires:\n  - {wire}\n")
    assert codes(diags) == ["E111"]
    assert (diags[0].pos.line, diags[0].pos.col) == (4, col)


def test_arrow_typo_is_reported_and_the_wire_still_read():
    d, diags = load_text("gflow: 1\nblocks: {}\nwires:\n  - a.y => b.u\n")
    assert codes(diags) == ["E111"] and "'=>'" in diags[0].what
    assert [(str(w.src), str(w.dst)) for w in d.wires] == [("a.y", "b.u")]


@pytest.mark.parametrize("text, line, col, words", [
    ("gflow: 1\nblocks:\n  a: {type: gain, k: 1\n  b: 2\n", 4, 4, "expected ',' or '}'"),
    ("gflow: 1\nblocks:\n\ta: {type: gain}\n", 3, 1, "'\\t'"),
    ("gflow: 1\nblocks: [a, b\n", 3, 1, "expected ',' or ']'"),
    ("gflow: 1\nname: 'unterminated\n", 3, 1, "found unexpected end of stream"),
    ("gflow: 1\n  blocks: {}\n", 2, 9, "mapping values are not allowed here"),
])
def test_yaml_syntax_errors_point_at_the_right_line_and_column(text, line, col, words):
    _, diags = load_text(text)
    assert codes(diags) == ["E100"]
    assert (diags[0].pos.line, diags[0].pos.col) == (line, col)
    assert words in diags[0].what


@pytest.mark.parametrize("where, text, line", [
    ("blocks", "gflow: 1\nblocks:\n  a: {type: step}\n  b: {type: step}\n  a: {type: gain, k: 1}\n", 5),
    ("block 'a'", "gflow: 1\nblocks:\n  a: {type: gain, k: 1, k: 2}\n", 3),
    ("'simulation'", "gflow: 1\nsimulation:\n  stop: 1\n  stop: 2\nblocks: {}\n", 4),
    ("the diagram", "gflow: 1\nblocks: {}\nblocks: {}\n", 3),
])
def test_duplicate_keys_are_found_although_pyyaml_keeps_the_last(where, text, line):
    d, diags = load_text(text)
    assert codes(diags) == ["E108"]
    assert diags[0].pos.line == line and where in diags[0].what
    assert "already defined at line" in diags[0].why


def test_the_first_of_duplicate_blocks_is_kept():
    d, _ = load_text("gflow: 1\nblocks:\n  a: {type: step}\n  a: {type: gain, k: 1}\n")
    assert d.blocks["a"].type == "step"


@pytest.mark.parametrize("value", [
    "!!python/object/apply:os.system ['echo hacked']", "!!python/object:os.system {}",
    "!!python/name:os.system", "!custom 3"])
def test_unsafe_tags_are_errors_and_never_built(value):
    d, diags = load_text(f"gflow: 1\nblocks:\n  c: {{type: constant, value: {value} }}\n")
    assert codes(diags) == ["E100"]
    assert "is not allowed" in diags[0].what and (diags[0].pos.line, diags[0].pos.col) == (3, 30)
    assert d.blocks["c"].params["value"].value is INVALID


def test_a_tagged_block_entry_is_refused_but_its_contents_still_read():
    d, diags = load_text("gflow: 1\nblocks:\n  c: !!python/object:os.system {type: gain, k: 1}\n")
    assert codes(diags) == ["E100"]
    assert d.blocks["c"].type == "gain"


def test_safe_standard_tags_are_fine():
    d, diags = load_text("gflow: 1\nblocks:\n  c: {type: constant, value: !!float 3}\n")
    assert diags == [] and d.blocks["c"].params["value"].value == 3.0


@pytest.mark.parametrize("text, code, what", [
    ("", "E101", "empty"),
    ("blocks: {}\n", "E101", "missing 'gflow: 1'"),
    ("gflow: 2\nblocks: {}\n", "E101", "unsupported format version 2"),
    ("gflow: 1\nblock: {}\n", "E101", "unknown section 'block'"),
    ("gflow: 1\nblocks: [a, b]\n", "E101", "must be a mapping"),
    ("gflow: 1\nblocks:\n  a: step\n", "E101", "must be a mapping"),
    ("gflow: 1\nblocks:\n  a: {k: 1}\n", "E102", "has no type"),
    ("gflow: 1\nblocks:\n  a: {type: [gain]}\n", "E102", "must be a block type name"),
    ("gflow: 1\nblocks:\n  a.b: {type: step}\n", "E108", "not a valid block name"),
    ("gflow: 1\nblocks: {}\nwires: a -> b\n", "E101", "'wires' must be a list"),
    ("gflow: 1\nblocks: {}\nwires:\n  - {a: b}\n", "E111", "must be written"),
    ("gflow: 1\nblocks: {}\nlog: [1.5]\n", "E114", "cannot read the logged signal"),
])
def test_structural_mistakes(text, code, what):
    _, diags = load_text(text)
    assert codes(diags)[:1] == [code]
    assert what in diags[0].what


def test_unknown_section_suggests_the_close_name():
    _, diags = load_text("gflow: 1\nblocks: {}\nwire: []\n")
    assert diags[0].fix == "did you mean 'wires'?"


def test_log_entries_name_inner_signals_and_subsystem_ports():
    d, diags = load_text("gflow: 1\nblocks: {}\nlog: [ctrl/pid.y, ctrl.u, out, 'a/b/c']\n")
    assert diags == []
    assert [(r.block, r.port) for r in d.log] == [("ctrl/pid", "y"), ("ctrl", "u"), ("out", None), ("a/b/c", None)]
    assert [r.pos.col for r in d.log] == [7, 19, 27, 33]


def test_log_all_means_every_output():
    d, _ = load_text("gflow: 1\nblocks: {}\nlog: all\n")
    assert d.log is None


def test_load_diagram_raises_with_every_mistake_when_no_sink_is_given(tmp_path):
    p = write(tmp_path, "d.yaml", "gflow: 3\nblocks:\n  a: {k: 1}\nextra: 1\n")
    with pytest.raises(DiagramError) as e:
        load_diagram(str(p))
    assert [d.code for d in e.value.diagnostics] == ["E101", "E102", "E101"]  # sorted by line
    assert [d.pos.line for d in e.value.diagnostics] == [1, 3, 4]


def test_missing_file():
    sink = DiagnosticSink()
    load_diagram("/nonexistent/d.yaml", sink)
    assert codes(sink.items) == ["E109"]


# --- subsystems ------------------------------------------------------------------------

CONTROLLER = """\
gflow: 1
blocks:
  e: {type: inport}
  k: {type: gain, k: 2.0}
  u: {type: outport}
wires:
  - e -> k
  - k -> u
"""


def test_subsystem_file_is_loaded_relative_to_the_including_file(tmp_path):
    write(tmp_path, "parts/ctrl.yaml", CONTROLLER)
    top = write(tmp_path, "top.yaml", """\
        gflow: 1
        blocks:
          c1: {type: subsystem, diagram: parts/ctrl.yaml}
          c2: {type: subsystem, diagram: parts/ctrl.yaml}
        """)
    d = load_diagram(str(top))
    c1, c2 = d.blocks["c1"].subsystem, d.blocks["c2"].subsystem
    assert list(c1.blocks) == ["e", "k", "u"]
    assert c1 is not c2  # the same file used twice: two independent copies


def test_missing_subsystem_file_suggests_the_close_name(tmp_path):
    write(tmp_path, "parts/controller.yaml", CONTROLLER)
    top = write(tmp_path, "top.yaml", "gflow: 1\nblocks:\n  c: {type: subsystem, diagram: parts/controler.yaml}\n")
    sink = DiagnosticSink()
    load_diagram(str(top), sink)
    assert codes(sink.items) == ["E109"]
    assert sink.items[0].fix == "did you mean 'parts/controller.yaml'?"
    assert (sink.items[0].pos.line, sink.items[0].pos.col) == (3, 33)


def test_subsystem_that_includes_itself_directly(tmp_path):
    top = write(tmp_path, "me.yaml", "gflow: 1\nblocks:\n  s: {type: subsystem, diagram: me.yaml}\n")
    sink = DiagnosticSink()
    load_diagram(str(top), sink)
    assert codes(sink.items) == ["E130"]
    assert "me.yaml -> me.yaml" in sink.items[0].what


def test_subsystem_that_includes_itself_through_another_file(tmp_path):
    write(tmp_path, "b/b.yaml", "gflow: 1\nblocks:\n  s: {type: subsystem, diagram: ../a.yaml}\n")
    top = write(tmp_path, "a.yaml", "gflow: 1\nblocks:\n  s: {type: subsystem, diagram: b/b.yaml}\n")
    sink = DiagnosticSink()
    load_diagram(str(top), sink)
    assert codes(sink.items) == ["E130"]
    assert sink.items[0].pos.file.endswith("b.yaml")
    assert "a.yaml -> b.yaml -> a.yaml" in sink.items[0].what


def test_subsystem_without_diagram(tmp_path):
    _, diags = load_text("gflow: 1\nblocks:\n  s: {type: subsystem}\n")
    assert codes(diags) == ["E105"]


def test_merge_keys_reuse_an_anchored_entry_and_own_keys_win():
    d, diags = load_text("""\
        gflow: 1
        blocks:
          g1: &g {type: gain, k: 2.0}
          g2: {<<: *g, k: 3.0}
          g3: {<<: [*g, {doc: two bases}]}
        """)
    assert diags == []
    assert (d.blocks["g2"].type, d.blocks["g2"].params["k"].value) == ("gain", 3.0)
    assert d.blocks["g3"].params["k"].value == 2.0 and d.blocks["g3"].doc == "two bases"


def test_merge_key_of_something_that_is_not_a_mapping():
    _, diags = load_text("gflow: 1\nblocks:\n  a: {<<: 3, type: step}\n")
    assert codes(diags) == ["E101"] and "'<<'" in diags[0].what


def test_only_true_and_false_are_booleans_as_in_yaml_1_2():
    """YAML 1.1's on/off/yes/no booleans would turn block names and values into True/False."""
    d, diags = load_text("""\
        gflow: 1
        blocks:
          on:  {type: constant, value: 1.0}
          off: {type: pid, setpoint_weighting: true, anti_windup: no}
        """)
    assert diags == [] and list(d.blocks) == ["on", "off"]
    assert d.blocks["off"].params["setpoint_weighting"].value is True
    assert d.blocks["off"].params["anti_windup"].value == "no"
