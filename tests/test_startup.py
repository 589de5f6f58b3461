"""Start-up: `gflow run` and `gflow check` of a plain diagram import only what they use.

Each command runs in a fresh interpreter, which then lists the heavy packages it has imported:
scipy, python-control, matplotlib, bokeh, networkx (only for a diagram with an algebraic loop),
pyserial (only for hardware) and dask (only for a distributed sweep) stay out of a simulation of
diagrams/maglev_pid.yaml. A test of what is imported, not of time (docs/performance.md times it).
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DIAGRAM = ROOT / "diagrams" / "maglev_pid.yaml"
HEAVY = ("scipy", "control", "matplotlib", "bokeh", "networkx", "serial", "dask")

PROBE = textwrap.dedent("""\
    import json, sys
    from gflow.cli import main
    status = main(sys.argv[2:])
    heavy = json.loads(sys.argv[1])
    print(json.dumps({"status": status, "imported": [m for m in heavy if m in sys.modules]}))
""")


def imported_by(*args: str) -> dict:
    """Run `gflow ARGS` in a fresh interpreter; its exit status and which of HEAVY it imported."""
    proc = subprocess.run([sys.executable, "-c", PROBE, json.dumps(HEAVY), *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("args", [
    ("run", str(DIAGRAM), "--quiet"),
    ("run", str(DIAGRAM), "--quiet", "--backend", "python"),
    ("check", str(DIAGRAM)),
    ("check", "--code", str(DIAGRAM)),
], ids=["run", "run --backend python", "check", "check --code"])
def test_a_plain_run_imports_no_heavy_package(args):
    got = imported_by(*args)
    assert got == {"status": 0, "imported": []}

