"""Fuzzing the front door: hostile files and seeded mutations of diagrams, through `gflow check` and
a short `gflow run`, must give no traceback, no hang and bounded memory: exit 0, 1 or 2 with
diagnostics in the file:line:col: error[Exxx] form.

The cases run in one subprocess (tests/fuzzing.py) under a memory limit (RLIMIT_AS) and a time
limit per case. CI runs FUZZ_CASES mutants; a long run on demand:

    GFLOW_FUZZ_CASES=20000 GFLOW_FUZZ_SEED=7 python -m pytest tests/test_fuzz.py
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HOSTILE = ROOT / "tests" / "hostile"
DRIVER = ROOT / "tests" / "fuzzing.py"
FUZZ_CASES = int(os.environ.get("GFLOW_FUZZ_CASES", "300"))
FUZZ_SEED = int(os.environ.get("GFLOW_FUZZ_SEED", "12"))
MEMORY_MB = 1536          # the whole fuzzing process, gflow and numpy included (~170 MB at rest)
STDERR_BOUND = 200_000    # characters of diagnostics a case may print (a file's content is never echoed)

DIAG_RE = re.compile(r"^.+?(:\d+:\d+)?: (error|warning)\[[EW]\d{3}\]: .+$")
DETAIL_RE = re.compile(r"^  (why|fix): .*$")
SUMMARY_RE = re.compile(r"^\d+ errors?(, \d+ warnings?)?$|^\d+ warnings?$")

# what each hostile file must give: the codes of `gflow check` (an empty set: it checks clean and runs)
EXPECTED = {
    "big_int_5000_digits.yaml": {"E100"}, "big_integer_param.yaml": {"E106"}, "big_integer_setting.yaml": {"E123"},
    "big_integer_vector.yaml": {"E106"}, "binary_tag.yaml": {"E106"}, "bomb_block_doc.yaml": {"E143"},
    "bomb_description.yaml": {"E143"}, "bomb_doc.yaml": {"E143"}, "bomb_log.yaml": {"E143"},
    "bomb_merge_keys.yaml": {"E143"}, "bomb_name.yaml": {"E143"}, "bomb_with_bad_tag.yaml": {"E143"},
    "bulk_list_broken.yaml": {"E100"}, "bulk_list_in_string.yaml": set(), "bulk_list_mixed.yaml": {"E106"},
    "control_chars.yaml": {"E140"}, "crlf.yaml": set(), "custom_tag_bomb.yaml": {"E100"},
    "deep_block_list.yaml": {"E142"}, "deep_flow.yaml": {"E142"}, "deep_flow_unclosed.yaml": {"E142"},
    "deep_mapping.yaml": {"E142"}, "deep_wire_list.yaml": {"E142"}, "delay_huge_buffer.yaml": {"E106"},
    "duplicate_anchor.yaml": {"E100"}, "empty.yaml": {"E101"}, "fine_log.yaml": {"E151"},
    "from_csv_binary.yaml": {"E107"}, "from_csv_dev_zero.yaml": {"E107"}, "from_csv_folder.yaml": {"E107"},
    "inf_param.yaml": {"E106"}, "invalid_utf8_in_comment.yaml": {"E140"}, "key_is_list.yaml": {"E101"},
    "latin1_name.yaml": {"E140"}, "logic_many_inputs.yaml": {"E106"}, "long_block_name.yaml": {"E100"},
    "long_line_name.yaml": set(), "long_run.yaml": {"E150", "E151"}, "many_signs.yaml": {"E107"},
    "max_step_denormal.yaml": {"E150", "E151"}, "min_max_many_inputs.yaml": {"E106"},
    "nan_in_matrix.yaml": {"E106"}, "nan_in_vector.yaml": {"E106"}, "nan_param.yaml": {"E106"},
    "nan_zpk.yaml": {"E106"}, "nul_after_block.yaml": {"E140"}, "numbers_as_names.yaml": {"E108", "E111", "E113"},
    "offset_inf.yaml": {"E106"}, "only_bom.yaml": {"E101"}, "only_comments.yaml": {"E101"},
    "output_step_denormal.yaml": {"E151"}, "overflow_param.yaml": {"E106"}, "overlong_utf8.yaml": {"E140"},
    "recursive_alias.yaml": {"E143"}, "sample_time_denormal.yaml": {"E150"}, "set_tag.yaml": {"E106"},
    "step_denormal.yaml": {"E150", "E151"}, "subsystem_dev_urandom.yaml": {"E109"},
    "subsystem_dev_zero.yaml": {"E109"}, "subsystem_folder.yaml": {"E109"}, "subsystem_passwd.yaml": {"E101"},
    "subsystem_proc.yaml": {"E101"}, "surrogate_utf8.yaml": {"E140"}, "tabs_everywhere.yaml": {"E100"},
    "timestamp_out_of_range.yaml": {"E100"}, "two_documents.yaml": {"E100"}, "undefined_alias.yaml": {"E100"},
    "utf16_bom.yaml": {"E140"}, "utf16_no_bom.yaml": {"E140"}, "utf32_bom.yaml": {"E140"}, "utf8_bom.yaml": set(),
    "version_float.yaml": {"E101"}, "version_list.yaml": {"E101"}, "version_true.yaml": {"E101"},
    "wires_numbers.yaml": {"E101"}, "x0_huge_loop.yaml": set(), "x0_huge_state_space.yaml": set(),
}
# a run after a clean check may fail (exit 1) with one of these
RUN_FAILURES = {"x0_huge_state_space.yaml": "E310"}


def drive(*args: str) -> list[dict]:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, str(DRIVER), "--memory-mb", str(MEMORY_MB), *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=3600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return [json.loads(line) for line in proc.stdout.splitlines()]


def problems_of(r: dict) -> list[str]:
    """What is wrong with one case's outcome: a crash, an exit status, output out of form."""
    out = []
    if r["crash"]:
        out.append(f"crashed:\n{r['crash']}")
        return out
    allowed = {0, 2} if r["cmd"] == "check" else {0, 1, 2}
    if r["status"] not in allowed:
        out.append(f"exit status {r['status']}")
    if "Traceback" in r["stderr"] or "Traceback" in r["stdout"]:
        out.append("a traceback on the output")
    if r["stderr_chars"] > STDERR_BOUND:
        out.append(f"{r['stderr_chars']} characters of diagnostics")
    if r["cmd"] == "check" and r["stderr_chars"] <= len(r["stderr"]):
        bad = [ln for ln in r["stderr"].splitlines()
               if not (DIAG_RE.match(ln) or DETAIL_RE.match(ln) or SUMMARY_RE.match(ln))]
        if bad:
            out.append(f"lines not in the diagnostic form: {bad[:3]}")
    return out


def codes(text: str) -> set[str]:
    return set(re.findall(r"error\[(E\d{3})\]", text))


@pytest.fixture(scope="module")
def hostile_outcomes() -> dict[str, list[dict]]:
    found: dict[str, list[dict]] = {}
    for r in drive(*sorted(str(p) for p in HOSTILE.glob("*.yaml"))):
        found.setdefault(r["case"], []).append(r)
    return found


def test_every_hostile_file_has_its_expectation():
    assert {p.name for p in HOSTILE.glob("*.yaml")} == set(EXPECTED)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_hostile_file_is_answered_as_a_mistake(name, hostile_outcomes):
    check, *run = hostile_outcomes[name]
    for r in (check, *run):
        assert not problems_of(r), problems_of(r)
    assert codes(check["stderr"]) == EXPECTED[name]
    assert check["status"] == (0 if not EXPECTED[name] else 2)
    if not EXPECTED[name]:  # checks clean: a short run, which ends or fails with a runtime error
        assert len(run) == 1
        want = RUN_FAILURES.get(name)
        assert run[0]["status"] == (1 if want else 0)
        assert codes(run[0]["stderr"]) == ({want} if want else set())


def test_seeded_mutations_of_the_diagrams_give_no_traceback_hang_or_blow_up(tmp_path):
    seeds = sorted(str(p) for p in [*ROOT.glob("diagrams/*.yaml"), *ROOT.glob("diagrams/invalid/*.yaml"),
                                     *HOSTILE.glob("*.yaml")])
    kept = tmp_path / "kept"  # the mutants that crash, to replay: gflow check FILE
    results = drive("--mutants", str(FUZZ_CASES), "--seed", str(FUZZ_SEED), "--workdir", str(tmp_path / "m"),
                    "--keep", str(kept), *seeds)
    checks = [r for r in results if r["cmd"] == "check"]
    assert len(checks) == FUZZ_CASES
    assert any(r["cmd"] == "run" for r in results)  # some mutants still check clean and run
    bad = {r["case"] + " " + r["cmd"]: problems_of(r) for r in results if problems_of(r)}
    assert not bad, f"kept in {kept}:\n" + json.dumps(bad, indent=1)[:5000]
