"""The JSON Schema of the diagram format (gflow/schema.py): the committed copy is the generator's output,
every example diagram names it and validates, and the invalid diagrams that are format mistakes fail it.

Documents are read as gflow reads them (PyYAML with YAML 1.2's booleans: gflow.yamlnodes), so `1e-4`
arrives as text, as it does in gflow; an editor's YAML 1.2 parser reads it as a number, and the
schema takes both.
"""

from __future__ import annotations

import glob
import json
import os
import re

import jsonschema
import pytest
import yaml

from gflow.cli import main
from gflow.library import load_library
from gflow.params import _is_number_text
from gflow.schema import INFINITY_TEXT, NUMBER_TEXT, SCHEMA_FILE, diagram_schema, schema_text
from gflow.sourcefile import SourceFileError, check_printable, decode_utf8, read_bytes
from gflow.yamlnodes import DiagramLoader, LimitError, compose

ROOT = os.path.join(os.path.dirname(__file__), "..")
DIAGRAMS = os.path.join(ROOT, "diagrams")
INVALID = os.path.join(DIAGRAMS, "invalid")
SCHEMA_PATH = os.path.join(ROOT, SCHEMA_FILE)
EXAMPLES = sorted(glob.glob(os.path.join(DIAGRAMS, "*.yaml")) + glob.glob(os.path.join(DIAGRAMS, "parts", "*.yaml")))
INVALID_NAMES = sorted(os.path.basename(p)[:-5] for p in glob.glob(os.path.join(INVALID, "*.yaml")))
EDITOR_FLOAT = re.compile(r"^[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?$")
MODELINE = re.compile(r"# yaml-language-server: \$schema=(\S+)\n")

# diagrams/invalid/NAME.yaml whose mistake is in the file's shape: the schema refuses them, at this place
# (a file in no list is taken for one of these, and must fail the schema too)
FORMAT_MISTAKES = {
    "algebraic_loop_with_other_mistake": "$.blocks.ref",   # unknown parameter 'finall'
    "bad_setting_value": "$.simulation.step",             # a step <= 0
    "bad_wire": "$.wires[0]",                             # '=>' is not an arrow
    "empty_file": "$",                                    # no mapping at all
    "huge_integer": "$.blocks.gain.k",                    # past the largest float
    "invalid_block_name": "$.blocks",                     # 'my-ref'
    "many_mistakes": "$.blocks.ref.type",                 # 'stpe' (and more)
    "missing_parameter": "$.blocks.gain",                 # gain without k
    "missing_type": "$.blocks.ref",
    "missing_version": "$",
    "name_not_text": "$.name",
    "negative_sample_time": "$.blocks.delay.sample_time",
    "nonfinite_parameter": "$.blocks.g1.k",               # .nan (and an offset of .inf)
    "setting_not_for_solver": "$.simulation.rtol",        # rtol with rk4
    "too_many_ports": "$.blocks.all.n",                   # n past its declared maximum
    "unknown_block_type": "$.blocks.gain.type",
    "unknown_parameter": "$.blocks.ref",
    "unknown_section": "$",
    "unknown_setting": "$.simulation",
    "unknown_solver": "$.simulation.solver",
    "version_true": "$.gflow",
    "wrong_parameter_type": "$.blocks.gain.k",
}
# ... whose mistake needs the diagram as a whole, or other files: valid against the schema, found by gflow check
SEMANTIC_MISTAKES = {
    "algebraic_loop": "a cycle of wires through feedthrough blocks: the graph, not one value",
    "improper_transfer_function": "num's degree against den's: a relation between two parameters",
    "log_too_large": "logged values estimated from stop, output_step and the log: a limit of the run",
    "missing_subsystem": "the file a subsystem names does not exist",
    "mutual_include": "two files include each other",
    "self_include": "a file includes itself",
    "subsystem_device": "the file a subsystem names is a device",
    "subsystem_folder": "the file a subsystem names is a folder",
    "port_needed": "whether a wire end may drop its port depends on that block's port count",
    "port_two_wires": "two wires to one input: a relation between wires",
    "sample_time_denormal": "a sample time > 0 that makes 10^320 hits: a limit of the run",
    "subsystem_unknown_port": "a subsystem's ports are the inports of another file",
    "too_many_states": "the states a transport delay's buffer_size makes, summed: a limit of the run",
    "too_many_steps": "steps estimated from the span and the step: a limit of the run",
    "unconnected_input": "an input no wire reaches: the wires against the blocks",
    "unknown_log_signal": "a logged port that block does not have, and a block that does not exist",
    "unknown_port": "a port the wire's block does not have: the schema does not know which block a name is",
    "wire_backwards": "which end of a wire is an input depends on the blocks",
    "wire_to_missing_block": "a wire naming a block that is not in 'blocks'",
    "duplicate_block_name": "a key written twice: YAML parsers keep one (editors flag it as a YAML error)",
}
# ... that are no YAML document a schema could see: the reader (gflow's, or the editor's) refuses them first
NOT_A_DOCUMENT = {
    "alias_bomb": "aliases past the values limit (E143)",
    "alias_inside_itself": "an alias inside the node it names (E143)",
    "not_utf8": "not UTF-8 text (E140)",
    "nul_byte": "a control character (E140)",
    "utf16": "UTF-16 text (E140)",
    "too_deep": "nesting past the depth limit (E142)",
    "unsafe_tag": "a Python tag safe loading refuses (E100)",
    "yaml_syntax": "not YAML (E100)",
    "yaml_tab": "a tab where YAML takes none (E100)",
}


def read_document(path: str):
    """The document as gflow reads it; raises when gflow's reader refuses the file before its contents."""
    text = decode_utf8(read_bytes(path, what="diagram file"))
    check_printable(text)
    compose(text)  # the depth and values limits, before anything is built
    return yaml.load(text, Loader=DiagramLoader)


class EditorLoader(DiagramLoader):
    """As an editor's YAML 1.2 parser reads numbers: 1e-4 is a float (to PyYAML's YAML 1.1, text)."""


EditorLoader.add_implicit_resolver("tag:yaml.org,2002:float", EDITOR_FLOAT, list("-+.0123456789"))


@pytest.fixture(scope="module")
def validator():
    with open(SCHEMA_PATH, encoding="utf-8") as f:
        return jsonschema.Draft202012Validator(json.load(f))


def test_the_committed_schema_is_generated_from_the_declarations():
    with open(SCHEMA_PATH, encoding="utf-8") as f:
        written = f.read()
    assert written == schema_text(), f"{SCHEMA_FILE} is out of date: gflow schema --out {SCHEMA_FILE}"


def test_the_schema_is_a_valid_draft_2020_12_schema():
    schema = diagram_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert set(schema["$defs"]["block"]["properties"]["type"]["enum"]) == set(load_library())


def test_draft_7_validators_read_it_the_same(validator):
    """Editors' validators (yaml-language-server's) apply draft-07's rules: the schema uses no keyword whose
    meaning changed after draft-07 (no $ref beside keywords that matter), so they find the same mistakes."""
    draft7 = jsonschema.Draft7Validator(validator.schema)
    paths = EXAMPLES + [os.path.join(INVALID, n + ".yaml") for n in INVALID_NAMES if n not in NOT_A_DOCUMENT]
    for path in paths:
        doc = read_document(path)
        assert sorted(e.json_path for e in draft7.iter_errors(doc)) == \
            sorted(e.json_path for e in validator.iter_errors(doc)), path


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: os.path.relpath(p, DIAGRAMS))
def test_every_example_diagram_names_the_schema_on_its_first_line_and_validates(path, validator):
    with open(path, encoding="utf-8") as f:
        first = f.readline()
    m = MODELINE.fullmatch(first)
    assert m, f"{path}: the first line must be '# yaml-language-server: $schema=<relative path to {SCHEMA_FILE}>'"
    assert os.path.samefile(os.path.join(os.path.dirname(path), m.group(1)), SCHEMA_PATH)
    errors = [f"{e.json_path}: {e.message}" for e in validator.iter_errors(read_document(path))]
    assert not errors, "\n".join(errors)
    with open(path, encoding="utf-8") as f:
        as_an_editor_reads_it = yaml.load(f.read(), Loader=EditorLoader)
    errors = [f"{e.json_path}: {e.message}" for e in validator.iter_errors(as_an_editor_reads_it)]
    assert not errors, "read as YAML 1.2 numbers:\n" + "\n".join(errors)


def test_the_lists_name_invalid_diagrams_that_exist():
    listed = set(FORMAT_MISTAKES) | set(SEMANTIC_MISTAKES) | set(NOT_A_DOCUMENT)
    assert listed <= set(INVALID_NAMES), f"gone: {sorted(listed - set(INVALID_NAMES))}"
    assert not set(FORMAT_MISTAKES) & set(SEMANTIC_MISTAKES)


@pytest.mark.parametrize("name", [n for n in INVALID_NAMES if n not in SEMANTIC_MISTAKES and n not in NOT_A_DOCUMENT])
def test_a_format_mistake_fails_the_schema_where_it_is(name, validator):
    """Every invalid diagram not listed as semantic (or as no document) is a format mistake the schema refuses."""
    errors = list(validator.iter_errors(read_document(os.path.join(INVALID, name + ".yaml"))))
    assert errors, (f"{name}.yaml passes the schema: if its mistake needs the diagram as a whole, list it in "
                    "SEMANTIC_MISTAKES with the reason")
    if name in FORMAT_MISTAKES:
        assert FORMAT_MISTAKES[name] in {e.json_path for e in errors}, [(e.json_path, e.message) for e in errors]


@pytest.mark.parametrize("name", sorted(SEMANTIC_MISTAKES))
def test_a_semantic_mistake_passes_the_schema(name, validator):
    # if the schema learns to see one of these, move it to FORMAT_MISTAKES
    errors = [f"{e.json_path}: {e.message}" for e in validator.iter_errors(
        read_document(os.path.join(INVALID, name + ".yaml")))]
    assert not errors, "\n".join(errors)


@pytest.mark.parametrize("name", sorted(NOT_A_DOCUMENT))
def test_a_file_that_is_no_document_is_refused_by_the_reader(name):
    with pytest.raises((SourceFileError, LimitError, yaml.YAMLError)):
        read_document(os.path.join(INVALID, name + ".yaml"))


def test_the_subsystem_parts_of_the_invalid_diagrams_are_valid_files(validator):
    for path in glob.glob(os.path.join(INVALID, "parts", "*.yaml")):
        assert not list(validator.iter_errors(read_document(path))), path


def test_every_declared_default_is_valid_for_its_parameter():
    """The schema agrees with the declarations: gflow.block checks every default against the parameter's
    own checks, and here against the parameter's schema."""
    from gflow.schema import _json_value
    schema = diagram_schema()
    for name, cls in sorted(load_library().items()):
        for decl in cls.params:
            if decl.required:
                continue
            one = jsonschema.Draft202012Validator(
                {"$ref": f"#/$defs/block.{name}/properties/{decl.name}", "$defs": schema["$defs"]})
            errors = [e.message for e in one.iter_errors(_json_value(decl.default))]
            assert not errors, f"{name}.{decl.name} default {decl.default!r}: {errors}"


def test_number_text_is_read_as_gflow_reads_it():
    samples = ["1e-4", " 2.5 ", "-3", "+.5", "1.", "1e+400", "1e", "e5", "0x10", "1_000", "one", "", "- 1", "inf",
               "-Infinity", "nan", "1.5.2"]
    for s in samples:
        finite_text = _is_number_text(s) and s.strip().lstrip("+-").lower() not in ("inf", "infinity", "nan")
        assert bool(re.fullmatch(NUMBER_TEXT.strip("^$"), s)) == finite_text, s
    for s in ("inf", "-inf", "+Infinity", " INF "):
        assert re.fullmatch(INFINITY_TEXT.strip("^$"), s) and _is_number_text(s)


def _validate(doc, validator) -> list[str]:
    return [f"{e.json_path}: {e.message}" for e in validator.iter_errors(doc)]


def test_what_the_schema_says_about_values(validator):
    def block(**entry):
        return {"gflow": 1, "blocks": {"b": entry}}
    ok = [block(type="gain", k="1e-4"), block(type="gain", k=2), block(type="saturation", lower="-inf", upper=1e300),
          block(type="saturation", lower=float("-inf"), upper=float("inf")), block(type="pid", n="none"),
          block(type="pid", n=None, kp=1, sample_time=0.01), block(type="transfer_function", num=1, den=[1, "2e3"]),
          block(type="sum", signs="+-+"), block(type="state_space", a=[[0, 1], [-1, 0]], b=[[0], [1]], c=[1, 0]),
          {"gflow": 1, "blocks": {}, "wires": ["a -> b.u1, c", "a.y->b"], "log": "all"},
          {"gflow": 1, "blocks": {}, "log": ["rig/beam.y", "ref"], "units": {"rig/beam.y": "mm"}},
          {"gflow": 1, "blocks": {}, "simulation": {"solver": "rk4", "step": None, "stop": "2"}}]
    for doc in ok:
        assert not _validate(doc, validator), doc
    bad = [block(type="gain", k=True), block(type="gain", k=float("inf")), block(type="gain", k="2 V"),
           block(type="sum", signs="+*"), block(type="transfer_function", num=[1], den=[]),
           block(type="pid", anti_windup="clamp"), block(type="gain", k=1, hardware={"type": "gain"}),
           {"gflow": 1, "blocks": {}, "wires": ["a.y -> b.u,"]}, {"gflow": 1, "blocks": {}, "wires": ["a.y b.u"]},
           {"gflow": 1, "blocks": {}, "wires": ["a.b.c -> d"]}, {"gflow": 1, "blocks": {}, "units": {"a.y": 3}},
           {"gflow": 1, "blocks": {}, "simulation": {"solver": "rk4", "atol": 1e-6}},
           {"gflow": 1, "blocks": {}, "simulation": {"stop": 0}},
           {"gflow": 1, "blocks": {}, "devices": {"nano": {"protocol": "linx", "baud": 1234}}},
           {"gflow": 1, "blocks": {}, "devices": {"nano": {"port": "/dev/ttyUSB0", "speed": 9600}}},
           {"gflow": 1, "blocks": {}, "panel": {"controls": [{"param": "pid.kp", "range": [0]}]}},
           {"gflow": 1, "blocks": {}, "panel": {"controls": ["pid"]}},
           {"gflow": 1, "blocks": {}, "panel": {"scopes": [{"title": "no signals"}]}},
           {"gflow": 1, "blocks": {}, "panel": {"window": -1}}]
    for doc in bad:
        assert _validate(doc, validator), doc


def test_gflow_schema_writes_the_file_and_prints_it(tmp_path, capsys):
    out = tmp_path / "s.json"
    assert main(["schema", "--out", str(out)]) == 0
    assert out.read_text(encoding="utf-8") == schema_text()
    capsys.readouterr()
    assert main(["schema"]) == 0
    assert capsys.readouterr().out == schema_text()
    assert main(["schema", "--out", str(tmp_path / "s.yaml")]) == 2
    assert "a JSON Schema is a .json file" in capsys.readouterr().err
