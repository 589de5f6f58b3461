"""`gflow check --target deployed`: what `gflow run --target deployed` would refuse, said before anything is built."""

from __future__ import annotations

from pathlib import Path

from gflow import cli

REPO = Path(__file__).resolve().parents[2]
DEPLOYED = str(REPO / "diagrams" / "maglev_pid_deployed.yaml")


def test_check_deployed_prints_what_the_chip_would_run(capsys):
    assert cli.main(["check", "--target", "deployed", DEPLOYED]) == 0
    out = capsys.readouterr().out
    assert "pid: sampled, 3 states" in out and "tick: 1 kHz" in out and "cycles a tick" in out


def test_check_deployed_code_prints_the_models_c(capsys):
    assert cli.main(["check", "--target", "deployed", "--code", DEPLOYED]) == 0
    out = capsys.readouterr().out
    assert "/* --- model.h --- */" in out and "void gf_reset(void)" in out and "gf_param[" in out


def test_a_block_with_no_c_form_is_refused_at_its_line(tmp_path, capsys):
    text = Path(DEPLOYED).read_text()
    entry = "  slew: {type: rate_limiter, rising: 1000.0, falling: -1000.0}"   # MAJOR state: no C form
    assert "  - pid -> beam.u\n" in text
    bad = text.replace("  - pid -> beam.u\n", "  - pid -> slew\n  - slew -> beam.u\n").replace(
        "blocks:\n", f"blocks:\n{entry}\n", 1)
    path = tmp_path / "slew.yaml"
    path.write_text(bad)
    (tmp_path / "parts").symlink_to(REPO / "diagrams" / "parts")
    assert cli.main(["check", "--target", "deployed", str(path)]) == 2
    err = capsys.readouterr().err
    assert f"slew.yaml:{bad.splitlines().index(entry) + 1}:" in err and "E460" in err
