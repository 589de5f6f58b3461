"""The command line: `gflow run`, `gflow check`, `gflow blocks`, their options, output and exit statuses."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from gflow.cli import main
from gflow.results import read_run

ROOT = Path(__file__).resolve().parents[1]

LOOP = """\
gflow: 1
simulation: {stop: 1.0, solver: rk4, step: 0.01}
blocks:
  ref:  {type: step, t_step: 0.1}
  err:  {type: sum, signs: "+-"}
  pid:  {type: gain, k: 2.0}
  beam: {type: transfer_function, num: [1.0], den: [1.0, 1.0]}
wires:
  - ref -> err.u1
  - beam -> err.u2
  - err -> pid
  - pid -> beam
log: [ref.y, beam.y]
"""


@pytest.fixture
def diagram(tmp_path):
    p = tmp_path / "loop.yaml"
    p.write_text(LOOP)
    return p


def gflow_cli(capsys, *args) -> tuple[int, str, str]:
    status = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return status, out, err


# --- gflow run -------------------------------------------------------------------------------

def test_run_writes_the_log_and_prints_a_short_summary(capsys, diagram, tmp_path):
    out_file = tmp_path / "run.csv"
    status, out, err = gflow_cli(capsys, "run", diagram, "--out", out_file)
    assert status == 0 and err == ""
    assert out.startswith("solver rk4: 100 steps, 0 rejected, ")
    assert " s wall" in out and f"logged 2 signals at 101 times -> {out_file}" in out
    r = read_run(str(out_file))
    assert r.names == ["ref.y", "beam.y"]
    # closed loop 2/(s + 3) on a unit step from 0.1 s
    exact = np.where(r.t < 0.1, 0.0, 2 / 3 * (1 - np.exp(-3 * (r.t - 0.1))))
    np.testing.assert_allclose(r["beam.y"], exact, atol=1e-7)


def test_run_quiet_prints_nothing(capsys, diagram, tmp_path):
    status, out, err = gflow_cli(capsys, "run", diagram, "--quiet", "--out", tmp_path / "r.npz")
    assert (status, out, err) == (0, "", "")
    assert read_run(str(tmp_path / "r.npz")).t[-1] == 1.0


def test_run_settings_on_the_command_line_override_the_file(capsys, diagram, tmp_path):
    out_file = tmp_path / "r.csv"
    status, out, _ = gflow_cli(capsys, "run", diagram, "--solver", "rk23", "--stop", "2", "--rtol", "1e-7",
                               "--atol", "1e-9", "--min-step", "1e-9", "--max-step", "0.05", "--step", "1e-3",
                               "--output-step", "0.25", "--out", out_file)
    assert status == 0 and out.startswith("solver rk23: ")
    r = read_run(str(out_file))
    assert r.t.tolist() == [0.25 * k for k in range(9)]
    exact = np.where(r.t < 0.1, 0.0, 2 / 3 * (1 - np.exp(-3 * (r.t - 0.1))))
    np.testing.assert_allclose(r["beam.y"], exact, atol=1e-6)


def test_run_set_changes_a_parameter(capsys, diagram, tmp_path):
    status, _, _ = gflow_cli(capsys, "run", diagram, "--set", "pid.k=1e-3", "--set", "beam.den=[1, 1]",
                             "-q", "-o", tmp_path / "r.csv")
    assert status == 0
    r = read_run(str(tmp_path / "r.csv"))
    gain = 1e-3 / (1 + 1e-3)
    assert r["beam.y"][-1] == pytest.approx(gain * (1 - np.exp(-(1 + 1e-3) * 0.9)), rel=1e-6)


@pytest.mark.parametrize("args, words", [
    (["--set", "pdi.k=3"], "error[E115]: --set pdi.k: no block 'pdi'"),
    (["--set", "pid.kk=3"], "error[E103]: unknown parameter 'kk' on block 'pid' (gain)"),
    (["--set", "pid.k"], "error[E115]: --set 'pid.k' needs '='"),
    (["--set", "pid.k=[1,"], "cannot read the value '[1,'"),
    (["--set", "pid.k=fast"], "error[E106]: bad value for 'k'"),
    (["--solver", "rk99"], "error[E120]: unknown solver 'rk99'"),
    (["--rtol", "1e-6"], "error[E122]: 'rtol' does not apply to the fixed-step solver 'rk4'"),
    (["--step", "-1"], "error[E123]: simulation setting 'step' must be > 0"),
    (["--out", "run.txt"], "must end in .csv or .npz"),
])
def test_run_mistakes_on_the_command_line_exit_2(capsys, diagram, tmp_path, args, words):
    status, out, err = gflow_cli(capsys, "run", diagram, *args)
    assert status == 2 and out == ""
    assert words in err and "Traceback" not in err
    if "E1" in words:
        assert err.startswith("<command line>: error[")


def test_run_of_an_invalid_diagram_exits_2_with_every_diagnostic(capsys, tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text(LOOP.replace("k: 2.0", "k: fast").replace("pid -> beam", "pid -> beam.in"))
    status, out, err = gflow_cli(capsys, "run", p)
    assert status == 2 and out == ""
    lines = p.read_text().splitlines()
    k_col = lines[5].index("fast") + 1
    in_col = lines[11].index("in", lines[11].index("beam.")) + 1
    assert f"{p}:6:{k_col}: error[E106]" in err and f"{p}:12:{in_col}: error[E104]" in err
    assert err.rstrip().endswith("2 errors")


def test_run_that_fails_while_running_exits_1_and_keeps_the_log(capsys, tmp_path):
    p = tmp_path / "div.yaml"
    p.write_text(textwrap.dedent("""\
        gflow: 1
        simulation: {stop: 2.0, solver: rk4, step: 0.1}
        blocks:
          one: {type: constant, value: 1.0}
          r:   {type: ramp, initial: -1.0}
          q:   {type: product, ops: "*/"}
        wires:
          - one -> q.u1
          - r -> q.u2
        """))
    out_file = tmp_path / "div.csv"
    status, out, err = gflow_cli(capsys, "run", p, "--out", out_file)
    assert status == 1
    assert f"{p}: error[E310]: block 'q' at t = 1 s: its output became Inf" in err
    assert f"what was logged until then is in {out_file}" in err
    assert read_run(str(out_file)).t[-1] == pytest.approx(0.9)


def test_ctrl_c_writes_what_was_logged_and_exits_130(capsys, diagram, tmp_path, ctrl_c_after_half_a_second):
    out_file = tmp_path / "part.csv"
    status, out, err = gflow_cli(capsys, "run", diagram, "--out", out_file)
    assert status == 130
    assert "interrupted at t = 0.5 s; what was logged is in" in err
    r = read_run(str(out_file))
    assert r.t[-1] == pytest.approx(0.5) and len(r.t) == 51


def test_run_reports_steps_forced_at_min_step(capsys, tmp_path):
    p = tmp_path / "stiff.yaml"
    p.write_text(textwrap.dedent("""\
        gflow: 1
        simulation: {stop: 1.0, solver: rk23, rtol: 1.0e-6, atol: 1.0e-9, min_step: 1.0e-3}
        blocks:
          s:   {type: step, t_step: 0.5}
          lag: {type: transfer_function, num: [1.0], den: [5.0e-4, 1.0]}
        wires:
          - s -> lag
        """))
    status, out, _ = gflow_cli(capsys, "run", p)  # (this once looped forever near the stop time)
    assert status == 0
    assert "steps accepted at min_step with the error above tolerance (at t = 0.501" in out


# --- gflow check -----------------------------------------------------------------------------

def test_check_several_files_reports_all_and_exits_2(capsys, diagram, monkeypatch):
    monkeypatch.chdir(ROOT)
    status, out, err = gflow_cli(capsys, "check", diagram, "diagrams/invalid/unknown_port.yaml",
                                 "diagrams/invalid/unknown_solver.yaml")
    assert status == 2
    assert out == f"{diagram}: ok (4 blocks, 1 continuous state, 0 discrete states, solver rk4)\n"
    assert "diagrams/invalid/unknown_port.yaml:9:18: error[E104]" in err
    assert "diagrams/invalid/unknown_solver.yaml:3:33: error[E120]" in err


def test_check_ok_exits_0_and_can_print_the_plan(capsys, diagram):
    status, out, err = gflow_cli(capsys, "check", diagram, "--plan")
    assert status == 0 and err == ""
    assert "evaluation order:" in out and "beam (transfer_function): x[0:1], continuous, no feedthrough" in out


def test_check_can_print_the_generated_code(capsys, diagram):
    """--code shows each block fused (its kernel, '# K<i>') or called (O<i>/D<i>)."""
    status, out, err = gflow_cli(capsys, "check", diagram, "--code")
    assert status == 0 and err == ""
    assert "# --- rhs ---" in out and "def rhs(t, x):" in out and "= x.tolist()" in out
    assert "2.0 * s" in out  # the gain's literal inside the fused code


def test_check_warns_about_settings_a_command_line_solver_ignores(capsys, tmp_path):
    p = tmp_path / "a.yaml"
    p.write_text(LOOP.replace("solver: rk4, step: 0.01", "solver: rk45, rtol: 1.0e-6"))
    status, out, err = gflow_cli(capsys, "check", p, "--solver", "euler")
    assert status == 0 and "ok" in out
    assert "warning[W122]: 'rtol' is ignored by the fixed-step solver 'euler'" in err
    assert err.rstrip().endswith("0 errors, 1 warning")


def test_run_shows_warnings_unless_quiet(capsys, tmp_path):
    p = tmp_path / "a.yaml"
    p.write_text(LOOP.replace("solver: rk4, step: 0.01", "solver: rk45, rtol: 1.0e-6"))
    status, out, err = gflow_cli(capsys, "run", p, "--solver", "euler", "--step", "0.01")
    assert status == 0 and out.startswith("solver euler: 100 steps") and "warning[W122]" in err
    assert gflow_cli(capsys, "run", p, "--solver", "euler", "--step", "0.01", "-q") == (0, "", "")


# --- gflow blocks, help, usage ---------------------------------------------------------------

def test_blocks_lists_the_library_and_describes_one(capsys):
    status, out, _ = gflow_cli(capsys, "blocks")
    assert status == 0 and "transfer_function" in out and "saturation" in out
    status, out, _ = gflow_cli(capsys, "blocks", "saturation")
    assert status == 0 and "lower" in out and "upper" in out
    status, _, err = gflow_cli(capsys, "blocks", "saturaton")
    assert status == 2 and "did you mean 'saturation'?" in err


@pytest.mark.parametrize("command", [[], ["run"], ["check"], ["blocks"]])
def test_help_on_each_command(capsys, command):
    status, out, _ = gflow_cli(capsys, *command, "--help")
    assert status == 0 and out.startswith("usage: gflow")


def test_run_help_lists_every_option(capsys):
    _, out, _ = gflow_cli(capsys, "run", "--help")
    for option in ("--solver", "--stop", "--step", "--rtol", "--atol", "--min-step", "--max-step",
                   "--output-step", "--set", "--out", "--quiet"):
        assert option in out


@pytest.mark.parametrize("args", [["run"], ["run", "x.yaml", "--stop", "soon"], ["frobnicate"], []])
def test_usage_mistakes_exit_2(capsys, args):
    status, _, err = gflow_cli(capsys, *args)
    assert status == 2 and "usage: gflow" in err


def test_missing_file_exits_2(capsys, tmp_path):
    status, _, err = gflow_cli(capsys, "run", tmp_path / "none.yaml")
    assert status == 2 and "error[E109]: no such diagram file" in err


# --- as a separate process -----------------------------------------------------------------------

def run_process(*args, cwd=ROOT):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "gflow.cli", *map(str, args)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=60)


def test_as_a_process_run_and_check(tmp_path, diagram):
    p = run_process("run", diagram, "--out", tmp_path / "run.csv")
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith("solver rk4: 100 steps") and read_run(str(tmp_path / "run.csv")).t[-1] == 1.0
    p = run_process("check", "diagrams/invalid/unknown_port.yaml")
    assert p.returncode == 2 and p.stdout == ""
    assert p.stderr == (ROOT / "diagrams/invalid/unknown_port.expected").read_text()


def test_a_long_run_shows_a_status_line_on_a_terminal_and_clears_it():
    """gflow run's status (a terminal only): where the run is, its steps and wall time, then erased."""
    import io
    from types import SimpleNamespace

    from gflow.commands.run import _Status
    from gflow.simulate import RunStats
    stream = io.StringIO()
    status = _Status(SimpleNamespace(start=0.0, stop=10.0), stream)
    status(2.5, RunStats(steps=4096, rejected=7))   # within its first second: nothing yet
    assert stream.getvalue() == ""
    status.next = 0.0                                # as if a second had passed
    status(2.5, RunStats(steps=4096, rejected=7))
    assert "t = 2.5 of 10 s (25 %), 4,096 steps, 7 rejected" in stream.getvalue()
    status.clear()
    assert stream.getvalue().endswith("\r\033[K")


def test_no_status_line_where_stderr_is_not_a_terminal(monkeypatch, capsys):
    """Captured or piped output gets no status line, even for a run it would be shown for."""
    from gflow.commands.run import _Status
    monkeypatch.setattr(_Status, "AFTER_S", 0.0)  # shown from the first progress call (8,042 steps: three)
    assert main(["run", os.path.join(os.path.dirname(__file__), "..", "diagrams", "maglev_pid.yaml")]) == 0
    assert "\r" not in capsys.readouterr().err
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)  # the same run "on a terminal" shows it
    assert main(["run", os.path.join(os.path.dirname(__file__), "..", "diagrams", "maglev_pid.yaml")]) == 0
    assert "\r  t = " in capsys.readouterr().err
