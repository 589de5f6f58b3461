"""The docs stay true: the block reference is the generator's output, the README's diagrams
and links exist, and the figures its tour quotes are recomputed (the other docs' figures:
tests/test_doc_figures.py)."""

from __future__ import annotations

import os
import re

import pytest

from gflow.blockdoc import markdown_reference
from gflow.library import load_library

ROOT = os.path.join(os.path.dirname(__file__), "..")


def test_block_reference_is_generated_from_the_declarations():
    with open(os.path.join(ROOT, "docs", "blocks.md"), encoding="utf-8") as f:
        written = f.read()
    assert written.strip() == markdown_reference(load_library()).strip(), \
        "docs/blocks.md is out of date: python -m gflow.blockdoc > docs/blocks.md"


def test_every_diagram_the_readme_names_exists():
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as f:
        readme = f.read()
    named = set(re.findall(r"diagrams/[\w/]+\.yaml", readme))
    assert "diagrams/maglev_pid.yaml" in named
    for path in named:
        assert os.path.exists(os.path.join(ROOT, path)), path


def test_every_doc_the_readme_links_exists():
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as f:
        readme = f.read()
    for link in re.findall(r"\]\(([\w/.-]+\.md)\)", readme):
        assert os.path.exists(os.path.join(ROOT, link)), link


def test_the_block_writing_example_runs_and_passes_its_own_checks(tmp_path):
    """docs/extending.md's Lag, defined in a fresh process (it must not join this session's registry):
    its step response is 1 - (1 - y0) e^(-t/tau), and its kernel is fused into the run."""
    import subprocess
    import sys
    import textwrap
    text = open(os.path.join(ROOT, "docs", "extending.md"), encoding="utf-8").read()
    code = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    diagram = tmp_path / "lag.yaml"
    diagram.write_text(textwrap.dedent("""\
        gflow: 1
        simulation: {stop: 2.0, solver: rk4, step: 1.0e-3}
        blocks:
          s: {type: step}
          l: {type: lag, tau: 0.5, y0: 0.2}
        wires: [s -> l]
        log: [l.y]
        """))
    check = code + textwrap.dedent(f"""
        import numpy as np, gflow
        m = gflow.load({str(diagram)!r})
        r = m.run()
        assert np.max(np.abs(r["l.y"] - (1 - 0.8 * np.exp(-r.t / 0.5)))) < 1e-12
        assert "# K1 derivative" in m.system.source["rhs"]
        print("ok")
        """)
    done = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr


def test_the_figures_the_readme_tour_quotes():
    """The tour's comments: 5 ms of delay is past the PID loop's delay margin; the stick-slip
    mass sticks where the spring can no longer beat the friction."""
    import numpy as np
    import gflow
    from doc_sessions import agrees, figures
    control = pytest.importorskip("control")
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as f:
        readme = f.read()
    delay_ms, = figures(readme, r"--set link.delay=0.005 --plot delay.png # NUM ms of latency: unstable")
    g = control.tf([337.5], [1, 8.1, 5994])
    pid = control.tf([6.55], [1]) + control.tf([149.36], [1, 0]) + control.tf([0.022e4, 0], [1, 1e4])
    _, pm, _, wg = control.margin(pid * g)
    assert float(delay_ms) / 1e3 > np.radians(pm) / wg
    x_stuck, = figures(readme, r"# dry friction: the mass sticks at x = NUM m")
    r = gflow.load(os.path.join(ROOT, "diagrams", "stick_slip.yaml")).run()
    assert agrees(x_stuck, r["pos.y"][-1])
    assert np.ptp(r["pos.y"][r.t > 8]) < 2 * 2.0 * 1e-4  # stuck: creeping below the 1e-4 m/s threshold for 2 s
