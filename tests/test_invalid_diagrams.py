"""The catalogue of invalid diagrams: each diagrams/invalid/*.yaml against the exact `gflow check` stderr it must give.

A message change shows as a diff of the .expected file. To accept new messages after
reviewing them: GFLOW_UPDATE_EXPECTED=1 python -m pytest tests/test_invalid_diagrams.py
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

from gflow.cli import main

ROOT = Path(__file__).resolve().parents[1]
INVALID = ROOT / "diagrams" / "invalid"
CASES = sorted(p.name for p in INVALID.glob("*.yaml"))
UPDATE = os.environ.get("GFLOW_UPDATE_EXPECTED") == "1"
DIAG_RE = re.compile(r"^(?P<file>[^:\n]+):(?P<line>\d+):(?P<col>\d+): error\[(?P<code>E\d{3})\]: .+$", re.M)

# the code each file is about (many_mistakes.yaml: several at once)
EXPECTED_CODES = {
    "algebraic_loop.yaml": {"E201"}, "algebraic_loop_with_other_mistake.yaml": {"E103", "E201"},
    "bad_setting_value.yaml": {"E123"}, "bad_wire.yaml": {"E111"},
    "duplicate_block_name.yaml": {"E108"}, "empty_file.yaml": {"E101"},
    "improper_transfer_function.yaml": {"E107"}, "invalid_block_name.yaml": {"E108"},
    "missing_parameter.yaml": {"E105"}, "missing_subsystem.yaml": {"E109"}, "missing_type.yaml": {"E102"},
    "missing_version.yaml": {"E101"}, "mutual_include.yaml": {"E130"}, "negative_sample_time.yaml": {"E106"},
    "port_needed.yaml": {"E111"}, "port_two_wires.yaml": {"E112"}, "self_include.yaml": {"E130"},
    "setting_not_for_solver.yaml": {"E122"}, "subsystem_unknown_port.yaml": {"E104"},
    "unconnected_input.yaml": {"E113"}, "unknown_block_type.yaml": {"E102"}, "unknown_log_signal.yaml": {"E114"},
    "unknown_parameter.yaml": {"E103"}, "unknown_port.yaml": {"E104"}, "unknown_section.yaml": {"E101"},
    "unknown_setting.yaml": {"E121"}, "unknown_solver.yaml": {"E120"}, "unsafe_tag.yaml": {"E100"},
    "wire_backwards.yaml": {"E104"}, "wire_to_missing_block.yaml": {"E110"},
    "wrong_parameter_type.yaml": {"E106"}, "yaml_syntax.yaml": {"E100"}, "yaml_tab.yaml": {"E100"},
    "many_mistakes.yaml": {"E102", "E103", "E104", "E107", "E114", "E123"},
    # hostile and degenerate input: every one answered as an honest mistake is (docs/format.md, Limits)
    "not_utf8.yaml": {"E140"}, "nul_byte.yaml": {"E140"}, "utf16.yaml": {"E140"}, "too_deep.yaml": {"E142"},
    "alias_bomb.yaml": {"E143"}, "alias_inside_itself.yaml": {"E143"}, "huge_integer.yaml": {"E106"},
    "nonfinite_parameter.yaml": {"E106"}, "version_true.yaml": {"E101"}, "subsystem_folder.yaml": {"E109"},
    "subsystem_device.yaml": {"E109"}, "too_many_steps.yaml": {"E150"}, "log_too_large.yaml": {"E151"},
    "sample_time_denormal.yaml": {"E150"}, "too_many_states.yaml": {"E152"}, "too_many_ports.yaml": {"E106"},
    "name_not_text.yaml": {"E101"},
}


def check_stderr(name: str, capsys, monkeypatch) -> tuple[int, str, str]:
    monkeypatch.chdir(ROOT)  # messages name the file as given on the command line
    status = main(["check", f"diagrams/invalid/{name}"])
    out, err = capsys.readouterr()
    return status, out, err


def test_every_case_has_its_expected_text_and_code():
    expected = {p.name[:-len(".expected")] + ".yaml" for p in INVALID.glob("*.expected")}
    assert set(CASES) == set(EXPECTED_CODES), "list the new file's code in EXPECTED_CODES"
    if not UPDATE:
        assert expected == set(CASES), "a .yaml without its .expected, or the reverse"


@pytest.mark.parametrize("name", CASES)
def test_invalid_diagram_gives_its_expected_message(name, capsys, monkeypatch):
    status, out, err = check_stderr(name, capsys, monkeypatch)
    expected_file = INVALID / (name[:-len(".yaml")] + ".expected")
    if UPDATE:
        expected_file.write_text(err)
    assert status == 2
    assert out == ""
    assert "Traceback" not in err
    assert err == expected_file.read_text()


@pytest.mark.parametrize("name", CASES)
def test_invalid_diagram_reports_its_mistake_kind_only(name, capsys, monkeypatch):
    _, _, err = check_stderr(name, capsys, monkeypatch)
    found = [m.groupdict() for m in DIAG_RE.finditer(err)]
    assert {d["code"] for d in found} == EXPECTED_CODES[name]
    # every diagnostic has a why or a fix line, positions are 1-based and sorted
    assert err.count("  fix: ") == len(found)
    keys = [(d["file"], int(d["line"]), int(d["col"])) for d in found]
    assert all(line >= 1 and col >= 1 for _, line, col in keys)
    assert keys == sorted(keys)
    n = len(found)
    assert err.rstrip().endswith(f"{n} error{'s' if n != 1 else ''}")


def test_unsafe_tag_is_not_executed(capsys, monkeypatch, tmp_path):
    diagram = tmp_path / "d.yaml"
    marker = tmp_path / "executed"
    diagram.write_text("gflow: 1\nblocks:\n  ref: {type: constant, value: "
                       f"!!python/object/apply:os.system [\"touch {marker}\"]}}\n")
    assert main(["check", str(diagram)]) == 2
    assert not marker.exists()
    assert "!!python/object/apply:os.system' is not allowed" in capsys.readouterr().err


def test_many_mistakes_are_reported_all_at_once_in_file_order(capsys, monkeypatch):
    _, _, err = check_stderr("many_mistakes.yaml", capsys, monkeypatch)
    lines = [int(m["line"]) for m in DIAG_RE.finditer(err)]
    assert lines == [3, 5, 7, 8, 12, 14, 16]
