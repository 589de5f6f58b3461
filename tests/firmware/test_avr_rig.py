"""The maglev diagram under `gflow run --target hardware` against gflow's firmware on a simulated ATmega328P (simavr), the beam behind its pins.

The harness (firmware/sim/harness.c) runs the real ELF in real time and feeds A0 from the
seed paper's beam driven by the duties it sees on D9/D10, so this is the whole path of a
hardware run: session (9600, then 115200 negotiated with the firmware), one read and one
write exchange a tick, the outputs at 0 after the run. Skipped, with the reason, when the
AVR toolchain or simavr is not installed (tests/firmware/conftest.py).
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from gflow.results import read_run

pytestmark = pytest.mark.avr

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
MAGLEV_PID = os.path.join(REPO, "diagrams", "maglev_pid.yaml")


def test_maglev_pid_runs_on_the_simulated_firmware_and_leaves_its_outputs_at_0(sim_nano, tmp_path):
    board = sim_nano(beam=True, beam_offset_mm=1.0, record_period_s=0.01)
    out = tmp_path / "rig.csv"
    proc = subprocess.run([sys.executable, "-m", "gflow.cli", "run", MAGLEV_PID, "--target", "hardware",
                           "--device", f"nano={board.port}", "--stop", "1.0", "--out", str(out)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "every output set to 0" in proc.stdout
    assert "frames a tick" in proc.stdout
    assert board.wait_for("BAUD 115200", 1.0)  # the firmware switched its UART for the session
    # the board names its firmware, so a session may use the combined command (whether a tick
    # does depends on the diagram's actuation: docs/realtime.md)
    info = subprocess.run([sys.executable, "-m", "gflow.cli", "device", "info", board.port, "--no-negotiate"],
                          capture_output=True, text=True, timeout=30)
    assert info.returncode == 0, info.stderr
    assert "gflow 1" in info.stdout and "supported (one frame a control cycle)" in info.stdout

    r = read_run(str(out))
    np.testing.assert_allclose(r.t, np.arange(101) * 0.01, atol=1e-12)
    ran = np.isfinite(r["t_actual"])
    assert ran.sum() >= 5  # of 101: simavr and the continuous PID share 2 cores; a slow or busy machine skips many

    # the pins: driven during the run, both at 0 after it
    assert board.wait_duties({9: 0, 10: 0}) == {3: 0, 5: 0, 6: 0, 9: 0, 10: 0, 11: 0}
    rows = board.pwm_rows()
    assert rows[-1]["d9"] == 0 and rows[-1]["d10"] == 0
    driven = [row for row in rows if row["d9"] or row["d10"]]
    assert driven, "the run never drove the coil"
    assert max(abs(row["coil_v"]) for row in rows) > 1.0
    # what the runner read is what the beam did: the deflection it logged stays within the
    # range the harness's beam went through (in mm from the 1.0 mm rest), give or take a count
    y_sim = np.array([row["y_mm"] for row in rows]) - 1.0
    y_run = r["beam.y"]
    slack = 0.03  # one ADC count is 0.01-0.03 mm on the table between 1 and 2 mm
    assert y_run.max() <= max(y_sim.max(), 2.0) + slack and y_run.min() >= min(y_sim.min(), -1.0) - slack
    assert y_run.max() > 0.1  # the beam moved and the readings show it
