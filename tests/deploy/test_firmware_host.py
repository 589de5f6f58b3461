"""The deployed image's listener (firmware/gflow_deployed/deployed_core.cpp) compiled for the host
and run against fakes: `make -C firmware deployed-host-test` (firmware/test/deployed_host_test.cpp:
every command's answer byte for byte, its refusals, the stream frame, the host-silence watch, the
framing rules and 5,000 noise bursts). Skipped without g++."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

FIRMWARE = Path(__file__).resolve().parents[2] / "firmware"


def test_the_deployed_listener_on_the_host():
    if shutil.which("g++") is None or shutil.which("make") is None:
        pytest.skip("g++ or make not installed")
    proc = subprocess.run(["make", "-C", str(FIRMWARE), "deployed-host-test"], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    m = re.search(r"deployed core: (\d+) checks, (\d+) failed", proc.stdout)
    assert m and int(m[1]) > 5000 and int(m[2]) == 0
