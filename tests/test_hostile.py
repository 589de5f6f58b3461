"""Hostile and degenerate input answered as honest mistakes are: encodings, sizes, aliases, nesting,
non-finite numbers, runs that cannot finish, output paths (docs/format.md, Limits)."""

from __future__ import annotations

import os
import random
import re
import resource
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

import gflow
from gflow import budget, sourcefile, yamlnodes
from gflow.cli import main
from gflow.errors import DiagnosticSink, DiagramError
from gflow.loader import load_diagram, load_diagram_text
from gflow.outputs import FIGURE_FORMATS, check_output
from gflow.errors import UsageError
from gflow.params import FLOAT, LIMIT, VECTOR, ParamTypeError, to_float
from gflow.yamlvalues import NodeReader

ROOT = Path(__file__).resolve().parents[1]
MAGLEV_PID = str(ROOT / "diagrams" / "maglev_pid.yaml")
BASE = "gflow: 1\nblocks:\n  ref: {type: step}\n  g: {type: gain, k: 2.0}\nwires:\n  - ref -> g\n"


def diags_of_file(path) -> list:
    sink = DiagnosticSink()
    load_diagram(str(path), sink)
    return sink.items


def diags_of_text(text: str) -> list:
    sink = DiagnosticSink()
    load_diagram_text(text, "d.yaml", sink)
    return sink.items


# --- bytes that are not UTF-8 text --------------------------------------------------------------

def test_a_latin1_byte_is_named_with_its_line_and_column(tmp_path):
    p = tmp_path / "d.yaml"
    p.write_bytes("gflow: 1\nblocks:\n  caf\xe9: {type: step}\n".encode("latin-1"))
    [d] = diags_of_file(p)
    assert (d.code, d.pos.line, d.pos.col) == ("E140", 3, 6)
    assert "0xE9" in d.what and "UTF-8" in d.why and "'é'" in d.why and "UTF-8" in d.fix


def test_a_column_after_multibyte_characters_counts_characters(tmp_path):
    p = tmp_path / "d.yaml"
    p.write_bytes("gflow: 1\nname: \u00e9\u00e9\u00e9 ".encode() + b"\xff\n")
    [d] = diags_of_file(p)
    assert (d.pos.line, d.pos.col) == (2, 11)


@pytest.mark.parametrize("encoding, name", [("utf-16", "UTF-16"), ("utf-32", "UTF-32")])
def test_a_utf16_or_utf32_file_is_named_by_its_byte_order_mark(tmp_path, encoding, name):
    p = tmp_path / "d.yaml"
    p.write_bytes(BASE.encode(encoding))
    [d] = diags_of_file(p)
    assert (d.code, d.pos.line, d.pos.col) == ("E140", 1, 1) and name in d.what


def test_a_nul_byte_is_reported_where_it_is_and_utf16_without_mark_is_recognised(tmp_path):
    [d] = diags_of_text(BASE.replace("k: 2.0}", "k: 2.0}\x00"))
    assert (d.code, d.pos.line, d.pos.col) == ("E140", 4, 26) and "U+0000" in d.what
    p = tmp_path / "d.yaml"
    p.write_bytes(BASE.encode("utf-16-le"))
    [d] = diags_of_file(p)
    assert "UTF-16" in d.why


def test_a_utf8_byte_order_mark_is_fine(tmp_path):
    p = tmp_path / "d.yaml"
    p.write_bytes(b"\xef\xbb\xbf" + BASE.encode())
    assert diags_of_file(p) == []


# --- files that are not files, or too large -----------------------------------------------------

def test_a_fifo_a_device_and_a_folder_are_refused_without_reading(tmp_path):
    fifo = tmp_path / "pipe.yaml"
    os.mkfifo(fifo)  # opening it would wait for a writer: refused from its stat
    for path, kind in ((fifo, "named pipe"), ("/dev/zero", "device"), (tmp_path, "folder")):
        [d] = diags_of_file(path)
        assert d.code == "E109" and kind in d.what and d.fix != "check the file's permissions"


def test_a_file_past_the_size_limit_is_refused_from_its_size(tmp_path):
    p = tmp_path / "big.yaml"
    with open(p, "wb") as f:
        f.truncate(sourcefile.MAX_FILE_BYTES + 1)  # sparse: no disk used, nothing read
    [d] = diags_of_file(p)
    assert d.code == "E109" and "too large" in d.what and "64 MiB" in d.why


def test_a_subsystem_that_cannot_be_read_is_reported_at_its_diagram_line(tmp_path):
    (tmp_path / "folder").mkdir()
    p = tmp_path / "d.yaml"
    p.write_text("gflow: 1\nblocks:\n  s: {type: subsystem, diagram: folder}\n  z: {type: subsystem, diagram: /dev/zero}\n")
    found = diags_of_file(p)
    assert [(d.code, d.pos.file, d.pos.line, d.pos.col) for d in found] == [
        ("E109", str(p), 3, 33), ("E109", str(p), 4, 33)]


def test_a_text_file_included_as_a_subsystem_is_quoted_by_one_line_at_most(tmp_path):
    other = tmp_path / "notes.txt"
    other.write_text("first line of a long text " * 20 + "\nsecond line\nthird line\n")
    p = tmp_path / "d.yaml"
    p.write_text(f"gflow: 1\nblocks:\n  s: {{type: subsystem, diagram: {other}}}\n")
    [d] = diags_of_file(p)
    assert d.code == "E101" and "second line" not in d.why and len(d.why) < 100


@pytest.mark.parametrize("path", ["/dev/zero", "FIFO"])
def test_a_from_csv_table_that_is_not_a_regular_file_is_refused(tmp_path, path, capsys):
    if path == "FIFO":
        path = str(tmp_path / "t.csv")
        os.mkfifo(path)
    p = tmp_path / "d.yaml"
    p.write_text(f"gflow: 1\nsimulation: {{stop: 1}}\nblocks:\n  s: {{type: from_csv, file: {path}}}\n")
    assert main(["check", str(p)]) == 2
    err = capsys.readouterr().err
    assert "E107" in err and "not a file" in err and "Traceback" not in err


# --- aliases, nesting -------------------------------------------------------------------------

def laughs(levels: int, width: int) -> tuple[str, int]:
    """A document whose last anchor repeats the one before width times, levels deep, and its value count."""
    lines = ["gflow: 1", "doc:", "  - &l0 [" + ", ".join(["lol"] * width) + "]"]
    size = width + 1
    for i in range(1, levels):
        lines.append(f"  - &l{i} [" + ", ".join([f"*l{i - 1}"] * width) + "]")
        size = width * size + 1
    return "\n".join(lines) + f"\ndescription: *l{levels - 1}\n", size


def test_aliases_count_what_they_repeat_and_a_document_past_the_limit_is_refused_at_the_alias(monkeypatch):
    text, last = laughs(4, 5)  # l0..l3, then *l3 once more as the description
    root, _, _ = yamlnodes.compose(text)
    sizes = {}
    total = 1 + 2 + 1 + 2  # the root mapping, its keys 'gflow' and 1, 'doc' and its list, 'description'
    for i in range(4):
        sizes[i] = 6 if i == 0 else 5 * sizes[i - 1] + 1
        total += sizes[i]
    total += last  # the description's alias
    assert last == sizes[3]
    monkeypatch.setattr(yamlnodes, "MAX_VALUES", total)
    assert yamlnodes.compose(text)[0] is not None
    monkeypatch.setattr(yamlnodes, "MAX_VALUES", total - 1)
    with pytest.raises(yamlnodes.LimitError) as e:
        yamlnodes.compose(text)
    assert (e.value.code, e.value.mark.line + 1, e.value.mark.column + 1) == ("E143", 7, 14)


def test_a_billion_laughs_is_refused_before_it_is_built():
    text, size = laughs(9, 10)
    assert size > 10**9
    [d] = diags_of_text(text + "blocks: {}\n")
    assert d.code == "E143" and "4,000,000" in d.why


def test_an_unsafe_tag_among_aliases_is_looked_for_once_per_node(monkeypatch):
    text, _ = laughs(6, 10)  # 10^6 values, under the limit
    text = text.replace("[lol,", "[!!python/name:os.system lol,")
    calls = []
    real = NodeReader._contains_invalid
    monkeypatch.setattr(NodeReader, "_contains_invalid", lambda self, node: calls.append(1) or real(self, node))
    found = diags_of_text(text + "blocks: {}\n")
    assert {d.code for d in found} == {"E100"}
    assert len(calls) < 200  # one visit per distinct node (there are about 70), not per expanded value


@pytest.mark.parametrize("opening, closing", [("[", "]"), ("{a: ", "}")])
def test_nesting_is_read_to_the_limit_and_refused_past_it(opening, closing):
    depth = yamlnodes.MAX_DEPTH - 1  # the root mapping is one level
    ok = "gflow: 1\ndoc: " + opening * depth + "1" * (opening == "{a: ") + closing * depth + "\nblocks: {}\n"
    assert diags_of_text(ok) == []
    deep = ok.replace("doc: ", "doc: " + opening, 1).replace("\nblocks", closing + "\nblocks", 1)
    [d] = diags_of_text(deep)
    assert (d.code, d.pos.line, d.pos.col) == ("E142", 2, 6 + len(opening) * yamlnodes.MAX_DEPTH - len(opening))


# --- long number lists, read in bulk ----------------------------------------------------------

def test_a_long_number_list_is_read_as_yaml_reads_it_and_positions_after_it_stay_exact():
    rng = random.Random(5)
    tokens = [rng.choice(["1", "-0", "+17", "2.5", "1.", ".5", "-3.25e-2", "1e-4", "1.5e3", "7.0E+1"])
              for _ in range(yamlnodes.BULK_MIN_ITEMS + 10)]
    text = ("gflow: 1\nblocks:\n  t: {type: lookup_1d, x: [" + ", ".join(tokens) + "], zz: 1}\n"
            "  u: {type: gain, kk: 1}\n")
    root, bulk, _ = yamlnodes.compose(text)
    assert len(bulk) == 1
    want = yaml.load(text, Loader=yamlnodes.DiagramLoader)["blocks"]["t"]["x"]
    got = next(iter(bulk.values()))
    assert got == want and [type(v) for v in got] == [type(v) for v in want]
    found = {(d.code, d.what.split(":")[0], d.pos.line, d.pos.col) for d in diags_of_text(text) if d.code == "E103"}
    assert found == set()  # unknown parameters are check.py's: the loader keeps their positions
    sink = DiagnosticSink()
    d = load_diagram_text(text, "d.yaml", sink)
    assert d.blocks["t"].params["zz"].key_pos.col == text.splitlines()[2].index("zz") + 1
    assert (d.blocks["u"].params["kk"].key_pos.line, d.blocks["u"].params["kk"].key_pos.col) == (4, 19)


def test_a_list_written_inside_a_string_is_left_as_written():
    inner = "[" + ", ".join(f"{i}.0" for i in range(yamlnodes.BULK_MIN_ITEMS)) + "]"
    text = f"gflow: 1\ndescription: \"{inner}\"\nblocks: {{}}\n"
    d = load_diagram_text(text, "d.yaml", DiagnosticSink())
    assert d.description == inner


def test_a_million_coefficients_load_within_the_memory_limit(tmp_path):
    n = 10**6
    x = ", ".join(f"{i}.5" for i in range(n))
    p = tmp_path / "table.yaml"
    p.write_text("gflow: 1\nsimulation: {stop: 1}\nblocks:\n  r: {type: ramp}\n"
                 f"  t: {{type: lookup_1d, x: [{x}], y: [{x}]}}\nwires: [r -> t]\n")
    code = ("import resource, sys; resource.setrlimit(resource.RLIMIT_AS, (600 * 2**20, resource.RLIM_INFINITY));"
            "from gflow.cli import main; sys.exit(main(['check', sys.argv[1]]))")
    proc = subprocess.run([sys.executable, "-c", code, str(p)], capture_output=True, text=True, timeout=600,
                          env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "ok (2 blocks" in proc.stdout


# --- numbers -------------------------------------------------------------------------------------

def test_real_parameters_are_finite_unless_declared_limits():
    for v in (float("nan"), float("inf"), "-inf", "1e400", "nan", 10.0**200 * 10.0**200):
        with pytest.raises(ParamTypeError, match="finite"):
            FLOAT.convert(v)
    assert LIMIT.convert("-inf") == -np.inf and LIMIT.convert(float("inf")) == np.inf
    with pytest.raises(ParamTypeError, match="nan"):
        LIMIT.convert(float("nan"))
    with pytest.raises(ParamTypeError, match="too large"):
        to_float(10**400)
    with pytest.raises(ParamTypeError, match="item 2: expected a finite"):
        VECTOR.convert([1, 2.0, float("nan")])


def test_a_number_list_converts_the_same_at_c_speed_and_item_by_item():
    v = [1, 2.5, -3, 0.125, 10**20]
    assert np.array_equal(VECTOR.convert(v), np.array([float(x) for x in v]))
    assert np.array_equal(VECTOR.convert(v + ["1e-4"]), np.array([float(x) for x in v] + [1e-4]))
    with pytest.raises(ParamTypeError, match="item 1: expected a number, got the boolean true"):
        VECTOR.convert([1.0, True])


def test_gflow_true_and_1_0_are_not_the_version_1():
    for v in ("true", "1.0"):
        [d] = diags_of_text(BASE.replace("gflow: 1", f"gflow: {v}"))
        assert d.code == "E101" and "unsupported format version" in d.what


def test_an_infinite_derivative_at_the_start_is_a_runtime_error_not_a_division_by_zero(tmp_path, capsys):
    p = tmp_path / "d.yaml"
    p.write_text("gflow: 1\nsimulation: {stop: 1}\nblocks:\n  r: {type: step}\n"
                 "  p: {type: state_space, a: [[-10]], b: [[1]], c: [[1]], d: [[0]], x0: [1.0e308]}\nwires: [r -> p]\n")
    assert main(["run", str(p)]) == 1
    err = capsys.readouterr().err
    assert "E310" in err and "block 'p'" in err and "derivative" in err


# --- work estimates ------------------------------------------------------------------------------

def test_the_estimate_of_a_fixed_step_run_its_hits_and_its_log():
    m = gflow.load(MAGLEV_PID, settings={"solver": "rk4", "step": 1e-4, "output_step": 1e-3, "stop": 2.0})
    w = budget.estimate(m.plan, m.settings)
    assert w.steps == pytest.approx(2.0 / 1e-4) and w.rows == 2001
    assert w.values == 2001 * (1 + len(m.checked.log)) and w.states == m.plan.n_x + m.plan.n_z
    adaptive = gflow.load(MAGLEV_PID, settings={"max_step": 1e-3, "stop": 2.0})
    assert budget.estimate(adaptive.plan, adaptive.settings).steps == pytest.approx(2000)


def test_a_run_past_the_step_limit_is_refused_unless_forced(monkeypatch):
    m = gflow.load(MAGLEV_PID, settings={"solver": "rk4", "step": 1e-4, "output_step": 1e-3, "stop": 0.02})
    monkeypatch.setattr(budget, "MAX_STEPS", 100)
    with pytest.raises(DiagramError) as e:
        m.run()
    assert [d.code for d in e.value.diagnostics] == ["E150"] and "--force" in e.value.diagnostics[0].fix
    result = m.run(force=True)
    assert result.ok and len(result.t) == 21


def test_a_run_taking_far_more_steps_than_estimated_ends_at_the_limit_with_its_log(monkeypatch):
    m = gflow.load(MAGLEV_PID, settings={"stop": 0.2, "rtol": 1e-12, "atol": 1e-14})  # ~50,000 steps
    monkeypatch.setattr(budget, "MAX_STEPS", 5000)
    assert budget.estimate(m.plan, m.settings).steps < 5000  # the estimate lets it start
    result = m.run()
    assert result.error is not None and result.error.code == "E150" and "--force" in str(result.error)
    steps = result.stats.steps + result.stats.rejected
    assert 5000 < steps <= 5000 + 2 * 2048  # stopped at the first progress call past the limit
    assert len(result.t) >= 1 and result.t[-1] <= result.error.t < 0.2  # what was logged is kept
    assert m.run(force=True).ok


def test_a_run_that_cannot_be_counted_is_refused_even_forced():
    m = gflow.load(MAGLEV_PID)
    with pytest.raises(DiagramError) as e:
        m.run(output_step=1e-320, force=True)
    assert [d.code for d in e.value.diagnostics] == ["E151"] and "--force" not in e.value.diagnostics[0].fix


def test_check_reports_the_limits_and_force_lets_them_pass(tmp_path, capsys):
    p = tmp_path / "d.yaml"
    p.write_text(BASE + "simulation: {output_step: 1.0e-9}\n")
    assert main(["check", str(p)]) == 2
    assert "E151" in capsys.readouterr().err
    assert main(["check", "--force", str(p)]) == 0


# --- output paths, commands ----------------------------------------------------------------------

@pytest.mark.parametrize("path, words", [("x.bmpx", "must end in .png, .svg or .pdf"),
                                         ("x", "without an extension"),
                                         ("/nonexistent/x.png", "no folder '/nonexistent'")])
def test_an_output_path_is_checked_for_its_format_and_folder(path, words):
    with pytest.raises(UsageError, match=re.escape(words)):
        check_output(path, FIGURE_FORMATS, "--plot", command="run")


def test_an_output_path_that_is_a_folder_is_refused(tmp_path):
    with pytest.raises(UsageError, match="is a folder"):
        check_output(str(tmp_path), FIGURE_FORMATS, "-o", command="draw")


@pytest.mark.parametrize("argv", [
    ["run", MAGLEV_PID, "--plot", "x.bmpx"], ["run", MAGLEV_PID, "--plot", "/nonexistent/x.png"],
    ["run", MAGLEV_PID, "--out", "/nonexistent/run.csv"],
    ["analyze", MAGLEV_PID, "--input", "ref.y", "--output", "beam.y", "--bode", "x.bmpx"],
    ["draw", MAGLEV_PID, "-o", "/nonexistent/x.svg"],
    ["sweep", MAGLEV_PID, "--grid", "pid.kp=1,2", "--out", "/nonexistent/s.csv"],
])
def test_every_command_checks_its_output_paths_before_the_work(argv, capsys):
    assert main(argv) == 2
    out, err = capsys.readouterr()
    assert out == "" and "Traceback" not in err and argv[-1] in err


def test_a_misspelt_command_gets_a_did_you_mean(capsys):
    assert main(["rnu", MAGLEV_PID]) == 2
    assert "did you mean 'run'?" in capsys.readouterr().err


def test_the_sweep_progress_bar_stays_out_of_a_log(tmp_path, capsys):
    out = tmp_path / "s.csv"
    assert main(["sweep", MAGLEV_PID, "--grid", "pid.kp=5,6", "--stop", "0.02", "--out", str(out)]) == 0
    assert "\r" not in capsys.readouterr().err  # stderr is not a terminal here


def test_a_non_finite_set_value_names_the_command_line(capsys):
    assert main(["check", MAGLEV_PID, "--set", "pid.kp=nan"]) == 2
    err = capsys.readouterr().err
    assert "<command line>: error[E106]" in err and "finite" in err


def test_thousands_of_mistakes_print_the_first_hundred_and_count_the_rest(tmp_path, capsys):
    from gflow.errors import SHOWN_LIMIT
    blocks = "".join(f"  g{i}: {{type: gain, k: [1, 2]}}\n" for i in range(SHOWN_LIMIT + 150))
    path = tmp_path / "many.yaml"
    path.write_text(f"gflow: 1\nname: many\nblocks:\n{blocks}wires: []\n")
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("error[E106]") == SHOWN_LIMIT
    assert "... 150 more not shown (E106 x 150); `gflow check --all` shows every one" in err
    assert err.rstrip().endswith(f"{SHOWN_LIMIT + 150} errors")
    assert main(["check", "--all", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("error[E106]") == SHOWN_LIMIT + 150 and "not shown" not in err
    with pytest.raises(DiagramError) as e:                 # the API's error: all of them, its text capped
        gflow.load(str(path))
    assert len(e.value.errors) == SHOWN_LIMIT + 150 and str(e.value).count("error[E106]") == SHOWN_LIMIT


def test_a_sweeps_run_past_the_step_limit_fails_its_row_and_force_lets_it_go_on(monkeypatch):
    from gflow import sweep as sw
    monkeypatch.setattr(budget, "MAX_STEPS", 5000)
    settings = {"stop": 0.2, "rtol": 1e-12, "atol": 1e-14}            # ~50,000 steps, estimated far fewer
    res = sw.sweep(MAGLEV_PID, grid={"pid.kp": [5.0, 7.0]}, metrics=["beam.y"], settings=settings)
    assert [r["status"] for r in res.rows] == ["failed", "failed"]
    assert all("E150" in r["error"] and "--force" in r["error"] for r in res.rows)
    res = sw.sweep(MAGLEV_PID, grid={"pid.kp": [5.0, 7.0]}, metrics=["beam.y"], settings=settings, force=True)
    assert [r["status"] for r in res.rows] == ["ok", "ok"]
