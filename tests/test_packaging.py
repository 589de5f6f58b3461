"""The installed layout: the block library is gflow.blocks, and no top-level `blocks` is installed."""

import pathlib
import subprocess
import sys
import tomllib
import zipfile

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_every_package_of_gflow_is_listed_in_pyproject():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {"gflow." + ".".join(p.parent.relative_to(ROOT / "gflow").parts) if p.parent != ROOT / "gflow" else "gflow"
             for p in (ROOT / "gflow").rglob("__init__.py")}
    assert found | {"gflow.blocks"} == listed


def test_the_wheel_holds_gflow_blocks_and_no_top_level_blocks(tmp_path):
    # as `pip install .` builds it: in an isolated build environment (setuptools from the registry)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q",
                    "-w", str(tmp_path), str(ROOT)], check=True, capture_output=True, timeout=300)
    (wheel,) = tmp_path.glob("gflow-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "gflow/blocks/control.py" in names and "gflow/blocks/__init__.py" in names
    assert not [n for n in names if n.startswith("blocks/")]


def test_import_blocks_names_the_package_to_import():
    out = subprocess.run([sys.executable, "-c", "import blocks"], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode != 0 and "gflow.blocks" in out.stderr
