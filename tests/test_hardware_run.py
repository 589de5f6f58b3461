"""The maglev loop in real time against the virtual Nano, over a pty and over TCP: end to end, faults, Ctrl-C, and the sim twin against the virtual rig.

The board (gflow.hardware.virtual_nano.VirtualNano, its beam plant behind D9/D10 and A0)
runs in this process, so what it received can be inspected; the runner runs as `gflow run`
in a subprocess where the command line is the point, in-process otherwise. Timing is not
the point here (benchmarks/bench_realtime.py measures it): runs are short, the board
models 115200 baud, and the assertions on periods are medians, robust to the stalls of a
shared machine.
"""

from __future__ import annotations

import csv
import math
import os
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time
from fractions import Fraction

import numpy as np
import pytest

import gflow
from gflow import cli
from gflow.hardware import linx, realtime
from gflow.hardware.client import LinxClient
from gflow.block import REGISTRY, Block, Param, Port
from gflow.hardware.plants import BeamPlant, DiagramPlant, FixedPlant, HallCalibration, volts_to_counts
from gflow.hardware.virtual_nano import Faults, VirtualNano
from gflow.iodecl import ANALOG_IN, NEXT_TICK, PWM_OUT, IODecl
from gflow.params import FLOAT, INT, STR
from gflow.results import read_run

HERE = os.path.dirname(os.path.abspath(__file__))
DIAGRAMS = os.path.join(HERE, "..", "diagrams")
MAGLEV_PID = os.path.join(DIAGRAMS, "maglev_pid.yaml")
RIG_SIM = os.path.abspath(os.path.join(DIAGRAMS, "parts", "beam_rig_sim.yaml"))
RIG_NANO = os.path.abspath(os.path.join(DIAGRAMS, "parts", "beam_rig_nano.yaml"))
TICK = 0.01
PINS = (9, 10)

# The maglev loop with a controller that is well behaved at the rig's 10 ms (an integral
# action below the beam's resonance) and the rig subsystem on both sides: the twin in
# simulation, the Nano under --target hardware. The device opens at 9600 with no baud
# negotiation: a pty or a socket has no rate, and the board models 115200 itself.
RIG = """\
gflow: 1
name: maglev_rig
simulation: {{stop: {stop}, solver: rk23, rtol: 1.0e-6, atol: 1.0e-9, max_step: 1.0e-3, output_step: 1.0e-2}}
blocks:
  ref:  {{type: step, final: 0.2}}
  err:  {{type: sum, signs: "+-"}}
  pid:  {{type: pid, ki: 50.0}}
  sat:  {{type: saturation, lower: -12.0, upper: 12.0}}
  beam: {{type: subsystem, diagram: {sim}, hardware: {{type: subsystem, diagram: {nano}}}}}
wires:
  - ref -> err.u1
  - beam.y -> err.u2
  - err -> pid
  - pid -> sat
  - sat -> beam.u
log: [ref.y, beam.y, sat.y, beam/pwm.y]
devices:
  nano: {{protocol: linx, port: /dev/null, baud: 9600, timeout: {timeout}, retries: {retries}}}
"""


def rig(tmp_path, stop=0.5, timeout=0.1, retries=1, name="rig.yaml") -> str:
    path = tmp_path / name
    path.write_text(RIG.format(stop=stop, sim=RIG_SIM, nano=RIG_NANO, timeout=timeout, retries=retries))
    return str(path)


@pytest.fixture(params=["pty", "tcp"])
def listen(request) -> str:
    return "pty" if request.param == "pty" else "tcp://127.0.0.1:0"


def pwm_frames(board) -> list[tuple[float, dict]]:
    return list(board.pwm_history)


def assert_outputs_left_at_zero(board):
    """The last frame that set duties set both of the MDD3A's pins to 0, and only a disconnect followed."""
    last_t, last = pwm_frames(board)[-1]
    assert {pin: last.get(pin) for pin in PINS} == {9: 0, 10: 0}, last
    assert board.last_pwm[9] == 0 and board.last_pwm[10] == 0
    after = [cmd.cmd for t, cmd in board.frames if t > last_t]
    assert set(after) <= {linx.CMD_DISCONNECT}, [hex(c) for c in after]


def gflow_cli(*argv, timeout=60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gflow.cli", *argv], capture_output=True, text=True,
                          timeout=timeout)


def csv_rows(path) -> int:
    with open(path, newline="") as f:
        return max(0, len(list(csv.reader(f))) - 1)


def printed_stat(text: str, line_start: str, key: str) -> float:
    line = next(ln for ln in text.splitlines() if ln.strip().startswith(line_start))
    part = line.split(key, 1)[1].strip().split()[0].rstrip(",")
    return float(part) * 1e-3


# --- end to end ---------------------------------------------------------------------------------

def test_maglev_pid_runs_on_the_virtual_nano_end_to_end(tmp_path, listen):
    """The paper's diagram as it is, `gflow run --target hardware`: the session negotiates 115200."""
    out = str(tmp_path / "hw.csv")
    with VirtualNano(listen=listen, baud=9600, latency_ms=1.0) as board:
        proc = gflow_cli("run", MAGLEV_PID, "--target", "hardware", "--device", f"nano={board.url}",
                         "--stop", "0.5", "--out", out)
    assert proc.returncode == 0, proc.stderr
    r = read_run(out)
    np.testing.assert_allclose(r.t, np.arange(51) * TICK, rtol=0, atol=1e-12)  # one row a tick, t = 0 .. 0.5
    ta = r["t_actual"]
    ran = np.isfinite(ta)
    # the summary counts what the log holds
    assert f"{ran.sum()} of 51 ticks run, {51 - ran.sum()} skipped" in proc.stdout
    p = np.diff(ta[ran])
    # p50 by nearest rank: a period some tick had (numpy's inverted_cdf), printed to the microsecond
    assert printed_stat(proc.stdout, "period:", "p50") == pytest.approx(np.percentile(p, 50, method="inverted_cdf"),
                                                                        abs=1e-6)
    assert printed_stat(proc.stdout, "period:", "max") == pytest.approx(p.max(), abs=1e-6)
    np.testing.assert_allclose(r["lateness"][ran], ta[ran] - r.t[ran], atol=1e-12)
    assert np.all(r["lateness"][ran] >= 0)
    assert "every output set to 0" in proc.stdout
    # the board was driven at every tick that ran (one PWM frame each), then set to 0
    frames = pwm_frames(board)
    assert ran.sum() <= len(frames) <= ran.sum() + 2
    assert_outputs_left_at_zero(board)
    assert board.baud == 9600  # the session ended with a disconnect: the listener is back at 9600


@pytest.mark.parametrize("actuation,frames", [("same_tick", "2 frames a tick: analog read, then PWM set"),
                                              ("next_tick", "1 frame a tick: 0xFC00 (PWM set + analog read)")])
def test_a_cheap_controller_keeps_the_period(tmp_path, actuation, frames):
    """With a sampled PID (no stiff filter to integrate) the loop keeps its 10 ms at 115200."""
    out = str(tmp_path / "hw.csv")
    with VirtualNano(listen="tcp://127.0.0.1:0", baud=115200, latency_ms=1.0) as board:
        proc = gflow_cli("run", rig(tmp_path), "--target", "hardware", "--device", f"nano={board.url}",
                         "--set", f"beam/pwm.actuation={actuation}", "--out", out)
    assert proc.returncode == 0, proc.stderr
    assert frames in proc.stdout
    r = read_run(out)
    ran = np.isfinite(r["t_actual"])
    ta, k = r["t_actual"][ran], np.flatnonzero(ran)
    assert len(r.t) == 51 and len(ta) >= 20  # most ticks run (a slow or busy machine skips some)
    # the ticks that ran began on their own deadlines, 10 ms apart (a skipped one leaves a gap of 2)
    assert np.median(np.diff(ta) / np.diff(k)) == pytest.approx(TICK, rel=0.02)
    assert np.median(r["lateness"][np.isfinite(r["lateness"])]) < 0.3 * TICK  # (under 1 ms on a quiet machine)
    assert_outputs_left_at_zero(board)


# --- the twin and the rig -----------------------------------------------------------------------

def one_count_mm(y_mm: float) -> float:
    """One ADC count (5 V / 1023) in mm of displacement where the calibration table has y_mm."""
    cal = HallCalibration()
    slope = (cal(y_mm + 0.01) - cal(y_mm - 0.01)) / 0.02
    return 5.0 / 1023 / slope


@pytest.mark.parametrize("actuation", ["same_tick", "next_tick"])
def test_the_sim_twin_and_the_virtual_rig_agree_within_what_the_rig_adds(tmp_path, actuation):
    """Closed loop, 0.2 mm step: the twin (pwm_out and ADC quantization, 10 ms sampling, and for
    next_tick its one period of delay) against the virtual rig (the beam behind the board's pins).

    What the twin does not model is bounded explicitly: the rig samples the Hall sensor ~2 ms
    after the tick (latency + frame on the wire) and, with same_tick, applies the command a
    read round trip later (~4 ms): the slope of the response times that. Both quantizers are
    the same, so each reading is within half a count of its loop's displacement; where one
    loop's reading flips a count a tick before the other's, the integral action drives them
    apart by a count before it pulls them together: 2 counts (in mm, at the operating point)
    while the rig keeps its clock. A tick the rig skips (a stall of the machine: no I/O, held
    values; this VM stalls for 10-80 ms now and then) is no twin's: each one in a row may put
    the rig a further tick of the twin's largest change behind, and the loops need a few
    ticks more (3 counts) to come together again.
    """
    path = rig(tmp_path, stop=1.0)
    sets = {"beam/pwm.actuation": actuation}
    twin = gflow.load(path, set=sets).run()
    # the board in its own process, as a real one is: its timing is then not the runner's
    with _served_board() as url:
        rt = realtime.run(path, devices={"nano": url}, set=sets)
    assert rt.ended == "done", rt.message
    r = rt.result
    np.testing.assert_allclose(r.t, twin.t, atol=1e-12)  # both log once a tick
    y_twin, y_rig = twin["beam.y"], r["beam.y"]
    assert y_twin[-1] == pytest.approx(0.2, abs=0.03)  # the loop reached its set point
    count = one_count_mm(1.2)
    slope = np.max(np.abs(np.diff(y_twin))) / TICK
    unmodelled = slope * (0.002 + (0.004 if actuation == "same_tick" else 0.0))
    gap = np.abs(y_rig - y_twin)
    missed = np.isnan(r.extra["t_actual"])
    first_skip = int(np.argmax(missed)) if missed.any() else len(missed)
    assert np.max(gap[:first_skip], initial=0.0) <= 2 * count + unmodelled, \
        f"before any skipped tick: {np.max(gap[:first_skip]):.4f} mm"
    longest = max((len(run) for run in "".join("x" if m else " " for m in missed).split()), default=0)
    tol = 3 * count + unmodelled + longest * slope * TICK
    assert np.max(gap) <= tol, (f"twin and rig differ by {np.max(gap):.4f} mm > {tol:.4f} mm "
                                f"({missed.sum()} ticks skipped, {longest} in a row)")
    # and they are not the same computation: the rig's readings are the board's, one frame a tick
    # where the read carries a write (0xFC00), the plain analog read where it has none to carry
    read = "0xFC00 (PWM set + analog read)" if actuation == "next_tick" else "analog read, then PWM set"
    assert rt.devices and read in rt.devices[0]
    # the command the rig applied is the twin's kind of value: whole duty steps of 12/255 V
    steps = r["beam/pwm.y"] / (12.0 / 255)
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)


class _served_board:
    """`gflow device serve` (the beam, gflow's firmware, 115200, 1 ms latency) in a subprocess; yields its pty."""

    def __enter__(self) -> str:
        self.proc = subprocess.Popen([sys.executable, "-m", "gflow.cli", "device", "serve", "--listen", "pty",
                                      "--firmware", "gflow", "--baud", "115200", "--latency-ms", "1"],
                                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        return self.proc.stdout.readline().strip()

    def __exit__(self, *exc):
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.proc.stdout.close()


# --- faults ------------------------------------------------------------------------------------

def once_ticking(board, action, frames: int = 10) -> threading.Thread:
    """A thread that calls action() once the run has set the PWM `frames` times: the fault
    lands in the ticking loop however long loading and the session's start took."""
    def wait():
        deadline = time.monotonic() + 20.0
        while len(board.pwm_history) < frames and time.monotonic() < deadline:
            time.sleep(0.005)
        action()
    th = threading.Thread(target=wait, daemon=True)
    th.start()
    return th


def test_an_unplugged_board_ends_the_run_with_the_log_kept(tmp_path, listen):
    out = str(tmp_path / "hw.csv")
    with VirtualNano(listen=listen, baud=115200, latency_ms=1.0) as board:
        unplug = once_ticking(board, board.disconnect)
        rt = realtime.run(rig(tmp_path, stop=3.0), devices={"nano": board.url}, out=out)
        unplug.join()
    assert rt.ended == "failed" and rt.exit_status == 1
    assert "E405" in rt.message and "device 'nano'" in rt.message and "tick" in rt.message
    # every tick before the failure is on disk, the failing one (at most) is not
    r = read_run(out)
    assert len(r.t) == len(rt.result.t) >= 10 and csv_rows(out) == len(r.t)
    assert rt.result.t[-1] < 3.0
    # the board is gone: the runner tried to reach it again and says it could not set 0
    assert len(rt.safety) == 1 and "could not set the outputs of device 'nano' to 0" in rt.safety[0]


def test_a_dropped_link_is_reopened_to_set_the_outputs_to_0(tmp_path):
    """The TCP link breaks (not the board): the safe stop opens a new session and sets 0."""
    with VirtualNano(listen="tcp://127.0.0.1:0", baud=115200, latency_ms=1.0) as board:
        with _Proxy(board.url) as proxy:
            cutter = once_ticking(board, proxy.cut)
            rt = realtime.run(rig(tmp_path, stop=3.0), devices={"nano": proxy.url})
            cutter.join()
        assert rt.ended == "failed" and "E405" in rt.message
        assert rt.safety == []
        assert board.stats["connections"] == 2   # the run's session, and the one that set 0
        assert_outputs_left_at_zero(board)


def test_a_board_that_stops_answering_gets_its_outputs_set_to_0_when_it_answers_again(tmp_path, listen):
    # requests time out after 2 x (0.1 + 0.12) s; the stall lasts longer, the safe stop outlasts it
    with VirtualNano(listen=listen, baud=115200, latency_ms=1.0) as board:
        stalled_at = []
        stall = once_ticking(board, lambda: (stalled_at.append(len(board.pwm_history)), board.stall(1.0)))
        rt = realtime.run(rig(tmp_path, stop=3.0), devices={"nano": board.url})
        stall.join()
        frames_before_stall = pwm_frames(board)[:stalled_at[0]]
    assert rt.ended == "failed" and "E430" in rt.message and "no valid answer" in rt.message
    assert rt.safety == []
    assert frames_before_stall
    assert_outputs_left_at_zero(board)


def test_a_short_stall_costs_ticks_not_the_run(tmp_path):
    with VirtualNano(listen="pty", baud=115200, latency_ms=1.0) as board:
        stall = once_ticking(board, lambda: board.stall(0.15))
        rt = realtime.run(rig(tmp_path, stop=1.0, timeout=0.1, retries=3), devices={"nano": board.url})
        stall.join()
    assert rt.ended == "done", rt.message
    assert rt.ticks.overruns >= 1 and rt.ticks.skipped >= 10  # 0.15 s of silence and a retry gap at 10 ms
    missed = np.isnan(rt.result.extra["t_actual"])
    assert missed.sum() == rt.ticks.skipped
    assert "retries" in rt.devices[0] and " 0 retries" not in rt.devices[0]
    assert_outputs_left_at_zero(board)


def test_ctrl_c_stops_the_command_with_status_130_and_the_outputs_at_0(tmp_path, listen):
    out = tmp_path / "hw.csv"
    with VirtualNano(listen=listen, baud=115200, latency_ms=1.0) as board:
        proc = subprocess.Popen([sys.executable, "-m", "gflow.cli", "run", rig(tmp_path, stop=30.0), "--target",
                                 "hardware", "--device", f"nano={board.url}", "--out", str(out)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline and (not out.exists() or csv_rows(out) < 20):
                time.sleep(0.02)
            assert csv_rows(out) >= 20, "the run did not start"
            proc.send_signal(signal.SIGINT)
            stdout, stderr = proc.communicate(timeout=10)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert proc.returncode == 130, stderr
    assert "interrupted at t = " in stderr and "every output set to 0" in stderr
    r = read_run(str(out))
    assert 20 <= len(r.t) < 3000 and r.t[-1] < 30.0
    assert_outputs_left_at_zero(board)


def test_a_port_nobody_answers_on_fails_before_the_loop(tmp_path):
    with VirtualNano(listen="pty", baud=115200, faults=Faults(stall_at_s=0.0, stall_s=60.0)) as board:
        proc = gflow_cli("run", rig(tmp_path), "--target", "hardware", "--device", f"nano={board.url}")
    assert proc.returncode == 1
    assert "no LINX board answers" in proc.stderr and "the run failed" in proc.stderr


def test_mistakes_stop_a_hardware_run_before_any_port_opens(tmp_path):
    proc = gflow_cli("run", MAGLEV_PID, "--target", "hardware", "--device", "nanoo=/dev/ttyUSB9")
    assert proc.returncode == 2 and "E446" in proc.stderr


# --- a diagram as the virtual board's plant -----------------------------------------------------

PLANT = """\
gflow: 1
name: beam_plant
description: the paper's beam behind the pins; u = coil volts, y = Hall volts
simulation: {solver: rk45, rtol: 1.0e-9, atol: 1.0e-12, max_step: 1.0e-3}
blocks:
  u:    {type: inport}
  beam: {type: transfer_function, num: [337.5], den: [1.0, 8.1, 5994.0]}
  at:   {type: bias, bias: 1.0}
  hall: {type: hall_sensor}
  y:    {type: outport}
wires:
  - u -> beam
  - beam -> at
  - at -> hall
  - hall -> y
"""


def test_a_diagram_plant_is_the_built_in_beam_when_it_models_the_same(tmp_path):
    path = tmp_path / "plant.yaml"
    path.write_text(PLANT)
    d, b = DiagramPlant(str(path)), BeamPlant()
    rng = np.random.default_rng(5)
    pwm = {9: 0, 10: 0}
    worst = 0.0
    for k in range(300):
        if k % 50 == 0:
            duty = int(rng.integers(0, 256))
            pwm = {9: duty, 10: 0} if k % 100 == 0 else {9: 0, 10: duty}
        dt = float(rng.uniform(2e-4, 4e-3))  # the board advances by whatever time passed
        d.advance(dt, pwm)
        b.advance(dt, pwm)
        worst = max(worst, abs(d.hall_volts - b.hall_volts))
        assert abs(d.analog_counts(0) - b.analog_counts(0)) <= 1
    assert worst < 1e-5  # volts: a 500th of an ADC count
    assert d.analog_counts(1) == 0 and "u = 12 V" in d.describe()


def test_device_serve_runs_a_diagram_plant(tmp_path):
    path = tmp_path / "plant.yaml"
    path.write_text(PLANT)
    proc = subprocess.Popen([sys.executable, "-m", "gflow.cli", "device", "serve", "--plant", str(path), "--listen",
                             "tcp://127.0.0.1:0", "--baud", "115200", "--latency-ms", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        url = proc.stdout.readline().strip()
        assert url.startswith("socket://"), proc.stderr.read() if proc.poll() is not None else url
        with LinxClient.open(url, 115200, negotiate_baud=False) as nano:
            rest = nano.analog_read([0])[0]
            nano.pwm_set({9: 200, 10: 0})
            time.sleep(1.2)   # the beam's transient decays as exp(-4.05 t)
            held = nano.analog_read([0])[0]
        y = 1.0 + 337.5 / 5994.0 * 12.0 * 200 / 255
        assert rest == volts_to_counts(HallCalibration()(1.0))
        assert abs(held - volts_to_counts(HallCalibration()(y))) <= 1
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    bad = tmp_path / "noports.yaml"
    bad.write_text("gflow: 1\nblocks:\n  g: {type: constant, value: 1}\n")
    done = gflow_cli("device", "serve", "--plant", str(bad))
    assert done.returncode == 2 and "needs an inport 'u' and an outport 'y'" in done.stderr


class _Proxy:
    """A TCP relay between the runner and the board whose link can be cut (the board stays up)."""

    def __init__(self, target_url: str):
        host, port = target_url[len("socket://"):].rsplit(":", 1)
        self.target = (host, int(port))
        self.server = socket.create_server(("127.0.0.1", 0))
        self.url = f"socket://127.0.0.1:{self.server.getsockname()[1]}"
        self.pair: tuple[socket.socket, socket.socket] | None = None
        self._stop = False
        self._thread = threading.Thread(target=self._accept, daemon=True)

    def __enter__(self):
        self._thread.start()
        return self

    def _accept(self):
        self.server.settimeout(0.1)
        while not self._stop:
            try:
                conn, _ = self.server.accept()
            except OSError:
                continue
            up = socket.create_connection(self.target)
            for s in (conn, up):
                s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.pair = (conn, up)
            for a, b in ((conn, up), (up, conn)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    @staticmethod
    def _pump(src, dst):
        try:
            while True:
                data = src.recv(4096)
                if not data:
                    break
                dst.sendall(data)
        except OSError:
            pass
        for s in (src, dst):
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            s.close()

    def cut(self):
        if self.pair:
            for s in self.pair:
                try:
                    s.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass

    def __exit__(self, *exc):
        self._stop = True
        self.cut()
        self.server.close()
        self._thread.join(timeout=1)


# --- the other hardware blocks on their devices -------------------------------------------------

def test_digital_out_writes_levels_when_they_change_and_leaves_0(tmp_path):
    path = tmp_path / "blink.yaml"
    path.write_text(textwrap.dedent("""\
        gflow: 1
        name: blink
        simulation: {stop: 0.3}
        blocks:
          wave: {type: pulse, period: 0.1, duty: 0.5}
          led:  {type: digital_out, device: nano, pin: 7, sample_time: 0.01}
        wires:
          - wave -> led
        log: [wave.y, led.y]
        devices:
          nano: {protocol: linx, port: /dev/null, baud: 9600}
        """))
    with VirtualNano(listen="pty", baud=115200, latency_ms=0.2) as board:
        rt = realtime.run(str(path), devices={"nano": board.url})
    assert rt.ended == "done", rt.message
    levels = [frame[7] for t, frame in board.digital_history]
    # high at 0, low at 0.05, high at 0.1, ... : one write a change, then the safe 0
    assert levels[:-1] == [1, 0, 1, 0, 1, 0, 1][:len(levels) - 1]
    assert 5 <= len(levels) - 1 <= 7 and levels[-1] == 0 and board.digital_out[7] == 0
    np.testing.assert_array_equal(rt.result["led.y"], (rt.result["wave.y"] > 0.5).astype(float))


def test_hardware_blocks_of_two_rates_talk_on_their_own_ticks(tmp_path):
    """analog_in every 10 ms, pwm_out every 30 ms (same_tick): the run ticks at 10 ms, reads the
    ADC every tick and sets the PWM every third one, with the commands its own hits computed."""
    path = tmp_path / "two_rates.yaml"
    path.write_text(textwrap.dedent("""\
        gflow: 1
        name: two_rates
        simulation: {stop: 0.6}
        blocks:
          adc: {type: analog_in, device: nano, channels: [0], sample_time: 0.01}
          cmd: {type: ramp, slope: 10.0}
          pwm: {type: pwm_out, device: nano, pins: [9], supply: 12.0, sample_time: 0.03}
        wires:
          - cmd -> pwm
        log: [adc.y, pwm.y]
        devices:
          nano: {protocol: linx, port: /dev/null, baud: 9600}
        """))
    assert cli.main(["check", "--target", "hardware", str(path)]) == 0
    with VirtualNano(listen="pty", baud=115200, latency_ms=0.2, custom_command=False) as board:
        rt = realtime.run(str(path), devices={"nano": board.url})
        reads = sum(1 for t, cmd in board.frames if cmd.cmd == linx.CMD_ANALOG_READ)
    assert rt.ended == "done", rt.message
    ran = rt.ticks.ran
    assert rt.ticks.period_s == pytest.approx(0.01) and ran >= 30  # of 61: a loaded machine skips some
    sets = [frame for t, frame in pwm_frames(board)]
    writes = sets[:-1]  # the last one is the safe 0
    assert reads == ran
    # each write is the duty of the ramp at a 30 ms hit (10 V/s * 0.03 k on 12 V, 255 steps), in
    # order; a tick the loaded machine skipped skips its write, so most hits, not all, are seen
    duties = [w[9] for w in writes]
    want = [_duties(Fraction(3, 10) * k, 12) for k in range(21)]
    assert duties[0] == 0 and all(any(d in w for w in want) for d in duties) and duties == sorted(duties)
    # the writes are those of the 30 ms hits among the ticks that ran (a skipped tick writes nothing;
    # under load the tick after a write, which is the longest, is the one most often skipped)
    ticks = np.round(rt.result.t[np.isfinite(rt.result.extra["t_actual"])] / 0.01).astype(int)
    hits = [want[k // 3] for k in ticks if k % 3 == 0]
    assert len(duties) == len(hits) and all(d in w for d, w in zip(duties, hits))


def _duties(volts: Fraction, supply: float) -> set[int]:
    """The duty round(255 min(|u|/supply, 1)) of an exact command: one value, or at a tie (x.5) the two
    either side (the command reaches the block as a float, a hair above or below the tie)."""
    x = min(Fraction(255) * abs(volts) / Fraction(supply), Fraction(255)) + Fraction(1, 2)
    d = math.floor(x)
    return {d, d - 1} if x == d and d > 0 else {d}
    assert len(duties) >= 7  # of 21 hits; the equality above is the check, this that there is something to check
    assert sets[-1][9] == 0


def test_serial_in_holds_the_latest_field_and_fails_when_the_lines_stop(tmp_path):
    server = socket.create_server(("127.0.0.1", 0))
    url = f"socket://127.0.0.1:{server.getsockname()[1]}"
    streaming = threading.Event()
    streaming.set()
    finished = threading.Event()

    sent = []  # the numbered lines the board sent

    def board():
        conn, _ = server.accept()
        threading.Timer(0.5, streaming.clear).start()  # 0.5 s of lines from the port's opening on
        k = 0
        while streaming.is_set():
            if k % 7:
                conn.sendall(f"t={k},{0.5 * k:.1f};ok\n".encode())
                sent.append(k)
            else:
                conn.sendall(b"garbage line\n")
            k += 1
            time.sleep(0.004)
        finished.wait(20.0)  # the line stays open, silent, until the run has ended (a timeout, not a lost link)
        conn.close()

    threading.Thread(target=board, daemon=True).start()
    path = tmp_path / "lines.yaml"
    path.write_text(textwrap.dedent("""\
        gflow: 1
        name: lines
        simulation: {stop: 2.0}
        blocks:
          count: {type: serial_in, device: scope, field: 0, timeout: 0.2, sample_time: 0.01}
          half:  {type: serial_in, device: scope, field: 1, timeout: 0.2, sample_time: 0.01}
        log: [count.y, half.y]
        devices:
          scope: {protocol: serial, port: /dev/null, baud: 115200}
        """))
    try:
        rt = realtime.run(str(path), devices={"scope": url})
    finally:
        finished.set()
    server.close()
    assert rt.ended == "failed" and "E430" in rt.message and "field" in rt.message and "0.2 s" in rt.message
    r = rt.result
    ran = np.isfinite(r.extra["t_actual"])
    count, half = r["count.y"][ran], r["half.y"][ran]
    # the latest line each tick, held: at the end, the last line the board sent (however many
    # the machine's load let it send in its 0.5 s)
    assert np.all(np.diff(count) >= 0) and len(sent) > 10 and count[-1] == sent[-1]
    np.testing.assert_allclose(half, 0.5 * count)             # both fields from the same line
    # the lines stop 0.5 s of wall time after the port opened, which is a little before the run's
    # t = 0: the run ends one timeout (0.2 s) after that
    assert 0.2 <= r.t[-1] <= 0.5 + 0.2 + 0.1
    assert "lines" in rt.devices[0] and "without the fields read" in rt.devices[0]


# --- a hardware block the hardware layer knows only by its declaration ---------------------------

class _Fan(Block):
    """A fan on one PWM pin: duty round(255 u) for u in 0..1; its safe value keeps it turning."""

    hardware = True
    inputs = (Port("u", doc="speed, 0..1"),)
    outputs = (Port("y", doc="the duty sent"),)
    params = (Param("device", STR, doc="device"), Param("pin", INT, doc="PWM pin"),
              Param("safe_duty", INT, default=40, doc="duty on every way out"),
              Param("sample_time", FLOAT, "s", gt=0, doc="period"))
    n_states = 1
    direct_feedthrough = False

    def hardware_io(self, p):
        return IODecl(PWM_OUT, p.device, (p.pin,), "pin", actuation=NEXT_TICK, safe=float(p.safe_duty))

    def output(self, t, x, u, p):
        return x[0]

    def update(self, t, x, u, p):
        return np.array([np.floor(255 * np.clip(u[0], 0.0, 1.0) + 0.5)])


class _Probe(Block):
    """Raw ADC counts of two channels, as one output each."""

    hardware = True
    inputs = ()
    outputs = (Port("a", doc="first channel"), Port("b", doc="second channel"))
    params = (Param("device", STR, doc="device"), Param("sample_time", FLOAT, "s", gt=0, doc="period"))
    n_states = 2
    direct_feedthrough = False

    def hardware_io(self, p):
        return IODecl(ANALOG_IN, p.device, (3, 5), "device")

    def output(self, t, x, u, p):
        return x[0], x[1]

    def update(self, t, x, u, p):
        return x.copy()


@pytest.fixture
def own_blocks(monkeypatch):
    for cls, name in ((_Fan, "test_fan"), (_Probe, "test_probe")):
        monkeypatch.setattr(cls, "type_name", name)
        monkeypatch.setattr(cls, "family", "tests")
        monkeypatch.setitem(REGISTRY, name, cls)


def test_a_block_type_of_its_own_is_driven_by_what_it_declares(tmp_path, own_blocks):
    """Neither block type is known to the hardware layer: the fan's duty goes out with the next
    tick's read (NEXT_TICK: one 0xFC00 frame a tick), its declared safe duty (40, not 0) is the
    last one set, and the probe outputs the counts the board reads on A3 and A5."""
    path = tmp_path / "fan.yaml"
    path.write_text(textwrap.dedent("""\
        gflow: 1
        name: fan
        simulation: {stop: 0.2}
        blocks:
          speed: {type: ramp, slope: 2.0}
          fan:   {type: test_fan, device: nano, pin: 6, sample_time: 0.01}
          probe: {type: test_probe, device: nano, sample_time: 0.01}
        wires:
          - speed -> fan
        log: [speed.y, fan.y, probe.a, probe.b]
        devices:
          nano: {protocol: linx, port: /dev/null, baud: 9600}
        """))
    assert cli.main(["check", "--target", "hardware", str(path)]) == 0
    with VirtualNano(listen="pty", baud=115200, latency_ms=0.2, plant=FixedPlant({3: 512, 5: 1001}),
                     firmware="gflow") as board:
        rt = realtime.run(str(path), devices={"nano": board.url})
    assert rt.ended == "done", rt.message
    assert "1 frame a tick: 0xFC00 (PWM set + analog read)" in rt.devices[0]
    r = rt.result
    ran = np.isfinite(r.extra["t_actual"])
    np.testing.assert_array_equal(r["probe.a"][ran], 512.0)
    np.testing.assert_array_equal(r["probe.b"][ran], 1001.0)
    # each frame sets the duty the previous tick computed, round(255 * 2 t), t = 0, 0.01, ...
    writes = [frame[6] for t, frame in pwm_frames(board)]
    want = [int(np.floor(255 * min(2.0 * 0.01 * k, 1.0) + 0.5)) for k in range(21)]
    assert writes[-1] == 40 and board.last_pwm[6] == 40
    assert writes[:-1] and all(w in want for w in writes[:-1]) and writes[:-1] == sorted(writes[:-1])
    np.testing.assert_array_equal(r["fan.y"][1:], [want[k] for k in range(len(r.t) - 1)])


def test_a_declared_pin_the_board_does_not_have_is_reported_at_its_parameter(tmp_path, own_blocks, capsys):
    path = tmp_path / "fan.yaml"
    path.write_text(textwrap.dedent("""\
        gflow: 1
        name: fan
        blocks:
          speed: {type: constant, value: 0.5}
          fan:   {type: test_fan, device: nano, pin: 7, sample_time: 0.01}
        wires:
          - speed -> fan
        devices:
          nano: {protocol: linx, port: /dev/null}
        """))
    assert cli.main(["check", "--target", "hardware", str(path)]) == 2
    err = capsys.readouterr().err
    assert f"{path}:5:" in err and "error[E442]" in err and "pin D7 cannot be PWM on a Nano" in err
