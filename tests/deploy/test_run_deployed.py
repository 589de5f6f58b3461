"""`gflow run --target deployed --device nano=sim`: the paper's PID on the simulated chip at 1 kHz
against gflow's continuous simulation of the same gains, --set and --set-at on the running
board, and the stop time, Ctrl-C and SIGTERM leaving every PWM pin at 0 (the harness's CSV).

The simulated chip runs as fast as it goes (`sim?speed=0`) where no wall-clock signal is sent.
"""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent / "fixtures"))
import deployed_sim as ds  # noqa: E402

from gflow import api  # noqa: E402
from gflow.deploy.run import PLANT_COLUMN, decimation, parse_set_at, sim_options  # noqa: E402
from gflow.errors import UsageError  # noqa: E402
from gflow.metrics import step_metrics  # noqa: E402

DIAGRAM = str(ds.REPO / "diagrams" / "maglev_pid_deployed.yaml")
CONTINUOUS = str(ds.REPO / "diagrams" / "maglev_pid.yaml")


def gflow_cli(*argv, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gflow.cli", *argv], capture_output=True, text=True,
                          timeout=timeout)


def read_log(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    heads = [h.split(" [")[0] for h in rows[0]]
    table = np.array(rows[1:], dtype=float)
    return {h: table[:, j] for j, h in enumerate(heads)}


def deployed(tmp_path, *extra, stop=1.2, speed="0"):
    pwm = tmp_path / "pwm.csv"
    out = tmp_path / "d.csv"
    proc = gflow_cli("run", DIAGRAM, "--target", "deployed", "--device", f"nano=sim?speed={speed}&pwm={pwm}",
                     "--stop", str(stop), "--out", str(out), *extra)
    return proc, out, pwm


@pytest.mark.avr
def test_the_paper_pid_on_the_chip_regulates_like_the_continuous_loop(tmp_path):
    ds.require_avr()
    proc, out, pwm = deployed(tmp_path, stop=1.2)
    assert proc.returncode == 0, proc.stderr
    assert "every output set to 0" in proc.stdout and "0 overruns" in proc.stdout
    assert set(ds.last_duties(pwm).values()) == {0}
    log = read_log(out)
    k = np.round(log["t"] * 1000).astype(int)
    # every tick to the stop time, at the board's 1 kHz (the simulated chip, flat out, may lose a row
    # in the pty when the machine is busy: the summary counts them)
    assert k[0] == 0 and 1180 <= k[-1] <= 1200 and np.all(np.diff(k) >= 1)
    assert len(k) >= 0.95 * 1201 and "0 dropped on the board" in proc.stdout
    # the same gains, continuous (a filtered derivative, no quantization), and the same step
    cont = api.run(CONTINUOUS, stop=1.2, set={"ref.final": 0.5, "ref.t_step": 0.1})
    mc = step_metrics(cont.t, cont["beam.y"], reference=np.where(cont.t >= 0.1, 0.5, 0.0), band=0.05)
    y = log[PLANT_COLUMN]                                                  # the simulated beam itself
    t = log["t"]
    # The ADC's count at this point of the Hall table is 0.024 mm (5 % of the step): the chip's
    # loop dithers by about a count around a level a count or two from the reference. So the
    # chip's beam is compared with the continuous loop's sample by sample, to within that
    # resolution, and its final value is the mean of the last 0.3 s. (The ringing's peaks sit
    # near the 90 % and 5 % lines, so rise and settling times jump by a period of it between
    # runs: docs/deploy.md has them.)
    count_mm = 0.25 / ((2.38 - 2.33) / 5.0 * 1023)                         # mm a count on that table segment
    y_cont = np.interp(t, cont.t, cont["beam.y"])
    assert np.max(np.abs(y - y_cont)) < 3 * count_mm
    assert np.sqrt(np.mean((y - y_cont) ** 2)) < count_mm
    final = np.mean(y[t > 0.9])
    assert abs(final - 0.5) < 2 * count_mm
    md = step_metrics(t, y, reference=log["ref.y"], final=final, band=0.05)
    assert md.overshoot - mc.overshoot < 100 * 2 * count_mm / 0.5
    settled = t > 0.6
    assert np.max(np.abs(log["beam.y"][settled] - y[settled])) < 3 * count_mm


@pytest.mark.avr
def test_set_and_set_at_change_the_running_loop_without_a_rebuild(tmp_path):
    ds.require_avr()
    plain, _, _ = deployed(tmp_path, stop=0.05)
    proc, out, pwm = deployed(tmp_path, "--set", "ref.final=0.3", "--set-at", "0.6:ref.final=0.5", stop=1.3)
    assert proc.returncode == 0, proc.stderr
    model_line = next(ln for ln in proc.stderr.splitlines() if "model " in ln and "deployed on" in ln)
    assert "rebuilt" not in model_line and model_line.split("model ")[1] in plain.stderr
    log = read_log(out)
    t, ref, y = log["t"], log["ref.y"], log[PLANT_COLUMN]
    assert set(ref[(t >= 0.1) & (t < 0.6)]) == {np.float32(0.3)}
    assert ref[-1] == np.float32(0.5)
    assert abs(np.mean(y[(t > 0.45) & (t < 0.6)]) - 0.3) < 0.03
    assert abs(np.mean(y[t > 1.15]) - 0.5) < 0.03
    assert set(ds.last_duties(pwm).values()) == {0}


def _running(pwm: Path, out: Path) -> subprocess.Popen:
    """`gflow run --target deployed` of the paper's loop on the simulated chip (30 s), once it says
    that the board runs."""
    ds.require_avr()
    proc = subprocess.Popen([sys.executable, "-m", "gflow.cli", "run", DIAGRAM, "--target", "deployed",
                             "--device", f"nano=sim?pwm={pwm}", "--stop", "30", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = ""
    deadline = time.monotonic() + 120
    while "running on the board" not in line and time.monotonic() < deadline:
        line = proc.stderr.readline()
        if not line and proc.poll() is not None:
            break
    if "running on the board" not in line:
        proc.kill()
        proc.communicate()
    assert "running on the board" in line
    return proc


@pytest.mark.avr
@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_ctrl_c_and_sigterm_stop_the_board_with_every_output_zero(tmp_path, sig, status):
    pwm, out = tmp_path / "pwm.csv", tmp_path / "d.csv"
    proc = _running(pwm, out)
    try:
        time.sleep(0.5)
        proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == status, stderr
    assert "every output set to 0" in stderr
    assert set(ds.last_duties(pwm).values()) == {0}
    assert len(read_log(out)["t"]) > 100


def _children(pid: int) -> list[int]:
    """The processes whose parent is pid (from /proc)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


@pytest.mark.avr
def test_a_board_that_stops_streaming_is_a_fault_and_is_stopped(tmp_path):
    """The simulated chip frozen (SIGSTOP) for longer than the link's retries last (3 x 0.5 s): the
    run fails, and the stop it sent, taken once the chip runs again, leaves every pin at 0."""
    pwm, out = tmp_path / "pwm.csv", tmp_path / "d.csv"
    proc = _running(pwm, out)
    try:
        time.sleep(0.3)
        harness = [p for p in _children(proc.pid) if "harness" in Path(f"/proc/{p}/cmdline").read_text()]
        assert len(harness) == 1
        os.kill(harness[0], signal.SIGSTOP)
        time.sleep(2.5)
        os.kill(harness[0], signal.SIGCONT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 1, stderr
    assert "the board stopped answering" in stderr and "the run failed; every output set to 0" in stderr
    assert set(ds.last_duties(pwm).values()) == {0}


class _TcpBridge:
    """A TCP server on 127.0.0.1 that passes bytes to and from a pty (a board behind socket://)."""

    def __init__(self, pty: str):
        import socket
        import threading

        import serial
        self.serial = serial.Serial(pty, 500000, timeout=0.01)
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.done = threading.Event()
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        import threading
        conn, _ = self.server.accept()
        conn.settimeout(0.01)

        def up():
            while not self.done.is_set():
                data = self.serial.read(4096)
                if data:
                    conn.sendall(data)
        threading.Thread(target=up, daemon=True).start()
        while not self.done.is_set():
            try:
                data = conn.recv(4096)
            except TimeoutError:
                continue
            if not data:
                break
            self.serial.write(data)
        conn.close()

    def close(self):
        self.done.set()
        self.server.close()
        time.sleep(0.05)
        self.serial.close()


@pytest.mark.avr
def test_a_board_behind_a_socket_url_runs_without_flashing(tmp_path):
    ds.require_avr()
    from gflow.deploy.emit import deploy
    from gflow.deploy.image import build
    model = deploy(DIAGRAM)
    image = build(model.header, model.c_source)
    out, pwm = tmp_path / "d.csv", tmp_path / "pwm.csv"
    with ds.simnano.SimulatedNano(elf=image.elf, beam=True, pwm_csv=pwm, speed=1) as sim:   # its host watch: real time
        bridge = _TcpBridge(sim.port)
        try:
            proc = gflow_cli("run", DIAGRAM, "--target", "deployed", "--device",
                             f"nano=socket://127.0.0.1:{bridge.port}", "--stop", "0.3", "--out", str(out))
        finally:
            bridge.close()
    assert proc.returncode == 0, proc.stderr
    assert "avrdude" not in proc.stderr and f"model {image.model_id}" in proc.stderr
    assert "every output set to 0" in proc.stdout
    t = read_log(out)["t"]
    assert len(t) >= 0.95 * 301 and PLANT_COLUMN not in read_log(out)    # no simulated chip of its own
    assert set(ds.last_duties(pwm).values()) == {0}


@pytest.mark.avr
def test_a_board_running_another_model_is_refused(tmp_path):
    ds.require_avr()
    echo = ds.echo_image()
    with ds.simnano.SimulatedNano(elf=echo.elf, pwm_csv=tmp_path / "pwm.csv") as sim:
        proc = gflow_cli("run", DIAGRAM, "--target", "deployed", "--device", f"nano={sim.port}", "--stop", "1")
    assert proc.returncode == 1
    assert f"the board runs model {echo.model_id}" in proc.stderr
    assert "avrdude" in proc.stderr                   # the flash line was printed (and run, where it exists)


def test_the_simulation_of_the_deployed_diagram_still_runs():
    result = api.run(DIAGRAM, stop=0.2)
    assert result.ok and len(result.t) == 201


@pytest.mark.parametrize("argv, text", [
    (["--target", "deployed", "--device", "nano=sim?speed=fast"], "the simulated chip takes"),
    (["--target", "deployed", "--device", "board=sim"], "the diagram has no device 'board'"),
    (["--target", "deployed", "--set-at", "soon:pid.kp=1"], "is not T:BLOCK.PARAM=VALUE"),
    (["--set-at", "1:pid.kp=1"], "are for --target deployed"),
])
def test_mistakes_on_the_command_line_exit_2(argv, text):
    proc = gflow_cli("run", DIAGRAM, *argv, "--stop", "0.1")
    assert proc.returncode == 2 and text in proc.stderr and "Traceback" not in proc.stderr


def test_set_at_and_sim_options_parse():
    assert parse_set_at(["1.5:pid.kp=8", "0.2:ref.final=0.3"]) == [(0.2, "ref.final", 0.3), (1.5, "pid.kp", 8)]
    with pytest.raises(UsageError):
        parse_set_at(["-1:pid.kp=8"])
    assert sim_options("sim") == {"speed": 1.0, "pwm": None, "step_us": 100, "pwm_wave": False}
    assert sim_options("sim?speed=0&pwm=/tmp/p.csv") == {"speed": 0.0, "pwm": Path("/tmp/p.csv"), "step_us": 100,
                                                         "pwm_wave": False}
    assert sim_options("sim?step_us=10")["step_us"] == 10
    assert sim_options("sim?speed=0&pwm_wave=1")["pwm_wave"] is True
    for bad in ("sim?step_us=0", "sim?step_us=2.5", "sim?step_us=5000", "sim?steps=10", "sim?pwm_wave=yes"):
        with pytest.raises(UsageError):
            sim_options(bad)


def test_the_diagrams_discretize_setting_reaches_the_chip_unless_the_flag_says_otherwise(tmp_path):
    """`simulation: discretize:` is the default of --discretize (run.prepare passes the flag's None on)."""
    import shutil
    from gflow.deploy.run import prepare
    shutil.copytree(Path(DIAGRAM).parent / "parts", tmp_path / "parts")
    text = Path(DIAGRAM).read_text().replace("sample_time: 0.001, lower: -12.0, upper: 12.0}", "n: 1000}")
    path = tmp_path / "d.yaml"
    path.write_text(text.replace("  output_step: 1.0e-3\n", "  output_step: 1.0e-3\n  discretize: zoh\n"))
    for flag, want in ((None, "zoh"), ("backward_euler", "backward_euler")):
        model = prepare(str(path), devices={}, settings={}, sets={}, set_at=[], method=flag)[1]
        assert model.method == want and f"pid: continuous, 2 states, discretized by {want}" in model.summary[0]


@pytest.mark.parametrize("rate, n_log", [(1000, 1), (1000, 4), (1000, 13), (2000, 4), (100, 13)])
def test_the_decimation_is_the_smallest_that_fits_the_wire(rate, n_log):
    d = decimation(rate, n_log)
    bytes_per_s = lambda d: rate / d * (6 + 4 + 4 * n_log)      # noqa: E731  a stream frame a row
    budget = 0.6 * 500_000 / 10                                   # 8N1 at 500000 baud, 60 % for the stream
    assert bytes_per_s(d) <= budget and (d == 1 or bytes_per_s(d - 1) > budget)


@pytest.mark.parametrize("entry, text", [("on_host_silent: maybe", "on_host_silent must be keep or stop"),
                                         ("host_timeout: 0", "bad host_timeout"),
                                         ("on_host_silnt: stop", "did you mean")])
def test_the_device_entry_says_what_a_silent_host_means(tmp_path, entry, text):
    import shutil
    (tmp_path / "parts").mkdir()
    for part in ("beam_rig_sim_1khz.yaml", "beam_rig_nano_1khz.yaml"):
        shutil.copy(ds.REPO / "diagrams" / "parts" / part, tmp_path / "parts" / part)
    source = Path(DIAGRAM).read_text().replace("on_host_silent: stop, host_timeout: 0.5", entry)
    (tmp_path / "d.yaml").write_text(source)
    proc = gflow_cli("check", str(tmp_path / "d.yaml"), "--target", "hardware")
    assert proc.returncode == 2 and text in proc.stderr and "d.yaml:" in proc.stderr


@pytest.mark.avr
def test_a_board_on_a_port_that_already_runs_the_model_is_not_flashed_again(tmp_path):
    ds.require_avr()
    from gflow.deploy.emit import deploy
    from gflow.deploy.image import build
    model = deploy(DIAGRAM)
    image = build(model.header, model.c_source)
    out, pwm = tmp_path / "d.csv", tmp_path / "pwm.csv"
    with ds.simnano.SimulatedNano(elf=image.elf, beam=True, pwm_csv=pwm, speed=1) as sim:   # a port path: a pty
        proc = gflow_cli("run", DIAGRAM, "--target", "deployed", "--device", f"nano={sim.port}", "--stop", "0.3",
                         "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "avrdude" not in proc.stderr and f"already runs model {image.model_id}: not flashed" in proc.stderr
    assert "every output set to 0" in proc.stdout and len(read_log(out)["t"]) >= 0.95 * 301
    assert set(ds.last_duties(pwm).values()) == {0}
