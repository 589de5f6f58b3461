"""A rig run's faults and timing as a user meets them, against the virtual Nano in this process: a lost link's statistics, Ctrl-C during the open, no empty log, zeroing a board that refuses PWM 0, the stall a run rides out, the frames of a read-only tick, --baud.

The board (gflow.hardware.virtual_nano.VirtualNano) runs in-process so that what it
received can be inspected; `gflow run` runs in a subprocess where the command line or a
signal is the point. Timing bounds are derived from the device entry's timeout and retries
(gflow.hardware.io.stall_ridden_out_s), with margins of a fraction of a timeout.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from gflow.hardware import io, linx, realtime
from gflow.hardware.device_config import LINX_BAUDS
from gflow.hardware.link import DEFAULT_RETRIES, RETRY_GAP_S
from gflow.hardware.transport import DEFAULT_TIMEOUT_S
from gflow.hardware.virtual_nano import Faults, VirtualNano

from test_hardware_run import assert_outputs_left_at_zero, gflow_cli, once_ticking, rig

HERE = os.path.dirname(os.path.abspath(__file__))
DOCS = os.path.join(HERE, "..", "docs")

HOLD = """\
gflow: 1
name: hold
simulation: {{stop: {stop}}}
blocks:
  v:   {{type: constant, value: 6.0}}
  pwm: {{type: pwm_out, device: nano, pins: [9, 10], supply: 12.0, sample_time: 0.01}}
wires:
  - v -> pwm
devices:
  nano: {{protocol: linx, port: /dev/null, baud: {baud}, timeout: 0.2, retries: 2{extra}}}
"""

READ_ONLY = """\
gflow: 1
name: watch
simulation: {stop: 0.3}
blocks:
  a0:   {type: analog_in, device: nano, channels: [0], sample_time: 0.01}
  seen: {type: gain, k: 2.0}
wires:
  - a0 -> seen
devices:
  nano: {protocol: linx, port: /dev/null, baud: 9600, timeout: 0.2, retries: 2}
"""


def hold(tmp_path, stop=0.2, baud=9600, **extra) -> str:
    path = tmp_path / "hold.yaml"
    path.write_text(HOLD.format(stop=stop, baud=baud, extra="".join(f", {k}: {v}" for k, v in extra.items())))
    return str(path)


def commands(board) -> list[int]:
    return [cmd.cmd for _, cmd in board.frames]


# --- a lost link keeps its statistics ----------------------------------------------------------

def test_after_a_lost_link_the_summary_keeps_the_sessions_statistics(tmp_path):
    with VirtualNano(listen="tcp://127.0.0.1:0", baud=115200, latency_ms=1.0) as board:
        unplug = once_ticking(board, board.disconnect)
        rt = realtime.run(rig(tmp_path, stop=3.0), devices={"nano": board.url})
        unplug.join()
        received = board.stats["frames"]
    assert rt.ended == "failed" and "E405" in rt.message
    stats = rt.links["nano"]
    # every frame the board answered before the unplug was counted by the run's session
    assert stats is not None and 10 <= stats.frames <= received
    summary = rt.summary()
    assert "not opened" not in summary
    assert f"device 'nano' (LINX on {board.url}): " in summary and f"{stats.frames} frames" in summary
    assert "round trip mean" in summary


# --- signals ------------------------------------------------------------------------------------

def test_ctrl_c_during_the_open_sends_no_frame_of_a_tick(tmp_path):
    """SIGINT while the session waits out its boot_wait: the open finishes, no tick runs, the
    outputs are set to 0, the session is closed, and no log file is made."""
    out = tmp_path / "hw.csv"
    with VirtualNano(listen="tcp://127.0.0.1:0", baud=115200, latency_ms=1.0) as board:
        proc = subprocess.Popen([sys.executable, "-m", "gflow.cli", "run", hold(tmp_path, stop=5.0, boot_wait=1.5),
                                 "--target", "hardware", "--device", f"nano={board.url}", "--out", str(out)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.monotonic() + 30
            while board.stats["connections"] < 1 and time.monotonic() < deadline:
                time.sleep(0.01)
            assert board.stats["connections"] == 1, "the run did not open the port"
            proc.send_signal(signal.SIGINT)     # the client is in its 1.5 s boot wait now
            stdout, stderr = proc.communicate(timeout=20)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        sent = commands(board)
        pwm = [duties for _, duties in board.pwm_history]
    assert proc.returncode == 130, stderr
    assert "interrupted while opening the devices, before the first tick" in stderr
    assert "every output set to 0" in stderr and f"no tick ran, so no {out} was written" in stderr
    assert not out.exists()
    # what the board got: the session's opening, the zeros of the safe stop, the disconnect
    assert linx.CMD_GET_DEVICE_NAME in sent
    tick_frames = {linx.CMD_ANALOG_READ, linx.CMD_GFLOW_EXCHANGE}
    assert not tick_frames & set(sent)
    assert pwm and all(set(d.values()) == {0} for d in pwm), pwm
    assert sent[-1] == linx.CMD_DISCONNECT


# --- no empty log ------------------------------------------------------------------------------

def test_a_failed_open_leaves_no_csv_and_an_earlier_one_as_it_was(tmp_path):
    out = tmp_path / "hw.csv"
    with VirtualNano(listen="pty", baud=115200, faults=Faults(stall_at_s=0.0, stall_s=60.0)) as board:
        proc = gflow_cli("run", rig(tmp_path), "--target", "hardware", "--device", f"nano={board.url}",
                         "--out", str(out))
        assert proc.returncode == 1 and "no LINX board answers" in proc.stderr
        assert not out.exists()
        assert f"no tick ran, so no {out} was written" in proc.stderr
        assert f"at 0 ticks (no tick ran: no {out} written)" in proc.stdout
        out.write_text("t,beam.y\n0.0,1.0\n")       # a log of an earlier run, same name
        proc = gflow_cli("run", rig(tmp_path), "--target", "hardware", "--device", f"nano={board.url}",
                         "--out", str(out))
    assert proc.returncode == 1
    assert out.read_text() == "t,beam.y\n0.0,1.0\n"


def test_an_npz_log_of_a_failed_open_is_not_written_either(tmp_path):
    out = tmp_path / "hw.npz"
    with VirtualNano(listen="pty", baud=115200, faults=Faults(stall_at_s=0.0, stall_s=60.0)) as board:
        proc = gflow_cli("run", rig(tmp_path), "--target", "hardware", "--device", f"nano={board.url}",
                         "--out", str(out))
    assert proc.returncode == 1, proc.stderr
    assert sorted(os.listdir(tmp_path)) == ["rig.yaml"]    # neither hw.npz nor its streamed hw.npz.part.csv


# --- zeroing a board that refuses PWM 0 --------------------------------------------------------

class RefusesDutyZero(VirtualNano):
    """The virtual Nano, except that a PWM set whose duties are all 0 is answered status 1 (not
    supported) and sets nothing; any other PWM set it applies as the Nano does."""

    def _pwm_set(self, args: bytes, t: float):
        pins, duties = linx.decode_pwm_duty(args)
        if duties and not any(duties):
            return linx.STATUS_NOT_SUPPORTED, b"", 0.0
        return super()._pwm_set(args, t)


@pytest.mark.parametrize("firmware", ["stock", "gflow"])
def test_a_board_that_refuses_pwm_0_gets_its_pins_written_low(tmp_path, firmware):
    with RefusesDutyZero(listen="pty", baud=115200, latency_ms=1.0, firmware=firmware) as board:
        rt = realtime.run(hold(tmp_path), devices={"nano": board.url})
        last_pwm_t = board.pwm_history[-1][0]
        driven = board.pwm_history[-1][1]
        low = [(t, levels) for t, levels in board.digital_history if t >= last_pwm_t]
        levels_now = dict(board.last_pwm)
    assert rt.ended == "done" and rt.exit_status == 0, rt.message
    assert rt.safety == []
    assert driven == {9: 128, 10: 0}                 # 6 V of 12 on the MDD3A's A pin: what the run drove
    assert low and low[-1][1] == {9: 0, 10: 0}       # then D9 and D10 written LOW: the zeros that took
    assert levels_now[9] == 0 and levels_now[10] == 0
    assert "the board refused PWM duty 0: D9, D10 written LOW by digital write instead" in rt.devices[0]


def test_a_board_that_takes_pwm_0_is_zeroed_by_pwm(tmp_path):
    with VirtualNano(listen="pty", baud=115200, latency_ms=1.0) as board:
        rt = realtime.run(hold(tmp_path), devices={"nano": board.url})
        assert board.digital_history == []
        assert_outputs_left_at_zero(board)
    assert rt.ended == "done" and "refused" not in rt.devices[0]


# --- the stall a run rides out -----------------------------------------------------------------

def test_the_stall_bound_is_retries_times_the_timeout():
    assert io.stall_ridden_out_s() == DEFAULT_RETRIES * DEFAULT_TIMEOUT_S == pytest.approx(1.5)
    assert io.stall_ridden_out_s(0.2, 2) == pytest.approx(0.4)
    assert io.stall_ridden_out_s(0.05, 2) == pytest.approx(2 * RETRY_GAP_S)  # a resend waits out the board's 100 ms
    assert io.stall_ridden_out_s(0.2, 2, 0.001) == pytest.approx(0.399)
    assert io.stall_fatal_s() == (1 + DEFAULT_RETRIES) * DEFAULT_TIMEOUT_S == pytest.approx(2.0)


def test_the_documented_stall_bound_is_the_codes():
    figure = f"{io.stall_ridden_out_s():g} s"
    with open(os.path.join(DOCS, "realtime.md")) as f:
        realtime_md = f.read()
    with open(os.path.join(DOCS, "hardware.md")) as f:
        hardware_md = f.read()
    row = next(ln for ln in realtime_md.splitlines() if ln.startswith("| the board stalls"))
    assert f"up to {figure}" in row, row
    stall_rows = [ln for ln in hardware_md.splitlines() if ln.startswith("| a stall")]
    assert stall_rows and f"({figure} with the defaults" in stall_rows[0], stall_rows
    text = " ".join(realtime_md.split())
    assert f"`stall_fatal_s`: {io.stall_fatal_s():g} s with the defaults" in text
    assert f"`gflow.hardware.io.stall_ridden_out_s`, {figure} with the defaults" in text


def _stalled_run(tmp_path, stall_s: float):
    with VirtualNano(listen="pty", baud=115200, latency_ms=1.0) as board:
        started = []
        stall = once_ticking(board, lambda: (started.append(time.monotonic()), board.stall(stall_s)))
        rt = realtime.run(rig(tmp_path, stop=1.5, timeout=0.2, retries=2), devices={"nano": board.url})
        stall.join()
        assert_outputs_left_at_zero(board)
    return rt


def test_a_stall_just_under_the_bound_is_ridden_out(tmp_path):
    bound = io.stall_ridden_out_s(0.2, 2)
    rt = _stalled_run(tmp_path, bound - 0.1)
    assert rt.ended == "done", rt.message
    assert rt.links["nano"].retries >= 1 and rt.links["nano"].timeouts >= 1
    assert rt.ticks.skipped >= 10          # 0.3 s without an answer at a 10 ms tick


def test_a_stall_just_over_the_fatal_bound_ends_the_run_saying_what_it_rides_out(tmp_path):
    bound = io.stall_ridden_out_s(0.2, 2)
    assert io.stall_fatal_s(0.2, 2) == pytest.approx(0.6)   # the retries and one early resend, all lost
    rt = _stalled_run(tmp_path, io.stall_fatal_s(0.2, 2) + 0.1)
    assert rt.ended == "failed" and rt.exit_status == 1
    assert "E430" in rt.message and "no valid answer" in rt.message
    m = re.search(r"silent longer than the ([\d.]+) s a run is sure to ride out \(2 retries x 0.2 s timeout\)",
                  rt.message)
    assert m, rt.message
    # the bound less the wire time of the tick's longest command, at the session's 9600 baud (the entry's)
    longest = linx.build_command(1, linx.CMD_GFLOW_EXCHANGE, linx.encode_exchange([0], [9, 10], [0, 0]))
    assert float(m.group(1)) == pytest.approx(bound - len(longest) * 10 / 9600, abs=5e-4)
    assert "; for a board that stalls longer, raise `retries` or `timeout` in its device entry" in rt.message
    assert rt.safety == []


# --- the frames of a tick ----------------------------------------------------------------------

def test_a_read_only_tick_uses_the_plain_analog_read(tmp_path):
    path = tmp_path / "watch.yaml"
    path.write_text(READ_ONLY)
    with VirtualNano(listen="pty", baud=115200, latency_ms=1.0, firmware="gflow") as board:
        rt = realtime.run(str(path), devices={"nano": str(board.url)})
        sent = commands(board)
    assert rt.ended == "done", rt.message
    assert "0xFC00" not in rt.devices[0] and "1 frame a tick: analog read" in rt.devices[0]
    assert linx.CMD_GFLOW_EXCHANGE not in sent
    assert sent.count(linx.CMD_ANALOG_READ) == rt.ticks.ran
    # 8 bytes on the wire a tick, where the combined exchange would be 10
    read = linx.build_command(1, linx.CMD_ANALOG_READ, linx.encode_analog_read([0]))
    exchange = linx.build_command(1, linx.CMD_GFLOW_EXCHANGE, linx.encode_exchange([0], [], []))
    assert (len(read), len(exchange)) == (8, 10)
    opening = rt.links["nano"].bytes_out - rt.ticks.ran * len(read)
    frames_before = rt.links["nano"].frames - rt.ticks.ran
    assert opening == pytest.approx(7 * frames_before, abs=16)  # the rest: the opening's commands, 7-8 bytes each


def test_a_same_tick_rig_reads_with_the_plain_read_then_writes(tmp_path):
    with VirtualNano(listen="pty", baud=115200, latency_ms=1.0, firmware="gflow") as board:
        rt = realtime.run(rig(tmp_path, stop=0.3), devices={"nano": board.url})
        sent = commands(board)
    assert rt.ended == "done", rt.message
    assert "2 frames a tick: analog read, then PWM set" in rt.devices[0]
    assert linx.CMD_GFLOW_EXCHANGE not in sent


# --- --baud ------------------------------------------------------------------------------------

def set_baud_frames(board) -> list[int]:
    return [linx.decode_u32(cmd.args, what="set baud") for _, cmd in board.frames if cmd.cmd == linx.CMD_SET_BAUD]


def test_baud_on_the_command_line_overrides_the_entry(tmp_path):
    with VirtualNano(listen="pty", baud=9600, latency_ms=1.0) as board:
        proc = gflow_cli("run", hold(tmp_path, baud=9600), "--target", "hardware", "--device", f"nano={board.url}",
                         "--baud", "57600")
        switched = set_baud_frames(board)
    assert proc.returncode == 0, proc.stderr
    assert switched[0] == 57600                      # the entry says 9600 (stay); --baud switched the board
    with VirtualNano(listen="pty", baud=9600, latency_ms=1.0) as board:
        proc = gflow_cli("run", hold(tmp_path, baud=115200), "--target", "hardware", "--device",
                         f"nano={board.url}", "--baud", "9600")
        switched = set_baud_frames(board)
    assert proc.returncode == 0, proc.stderr
    assert switched == []                            # --baud 9600: the session stays at the opening rate


@pytest.mark.parametrize("baud", ["250000", "12345", "0"])
def test_a_baud_the_board_cannot_take_is_a_usage_error_naming_it(tmp_path, baud):
    proc = gflow_cli("run", hold(tmp_path), "--target", "hardware", "--device", "nano=/dev/null", "--baud", baud)
    assert proc.returncode == 2
    assert f"gflow run: --baud {baud}: the board cannot take it" in proc.stderr
    assert ", ".join(map(str, LINX_BAUDS)) in proc.stderr and "Traceback" not in proc.stderr


def test_baud_in_a_simulation_is_a_usage_error(tmp_path):
    proc = gflow_cli("run", hold(tmp_path), "--baud", "115200")
    assert proc.returncode == 2 and "--baud 115200: a simulation has no link" in proc.stderr


def test_a_device_entry_with_a_baud_the_board_cannot_take_is_located(tmp_path):
    path = hold(tmp_path, baud=250000)
    proc = gflow_cli("check", path, "--target", "hardware")
    assert proc.returncode == 2
    line = next(i for i, ln in enumerate(open(path).read().splitlines(), 1) if "250000" in ln)
    assert re.search(rf"hold\.yaml:{line}:\d+: error\[E441\]: device 'nano': baud 250000 is not a rate the board "
                     "takes", proc.stderr), proc.stderr


# --- percentiles are observed values -----------------------------------------------------------

def test_period_percentiles_are_periods_some_tick_had():
    s = realtime.TickStats(0.01, planned=11)
    periods = [0.01, 0.02] * 5                       # half the ticks 10 ms apart, half 20 ms
    s.t_actual = list(np.concatenate([[0.0], np.cumsum(periods)]))
    s.t_nominal = list(np.arange(11) * 0.01)
    p = s.period_stats()
    assert p["p50"] == pytest.approx(0.01) and p["p99"] == pytest.approx(0.02)
    assert np.percentile(np.diff(s.t_actual), 50) == pytest.approx(0.015)   # what interpolation would say
    assert "p50 10.000, p99 20.000" in s.summary("skip")


@pytest.mark.parametrize("n", [1, 2, 7, 100, 101])
def test_nearest_rank_is_the_inverted_cdf(n):
    from gflow.hardware.tickstats import nearest_rank
    values = np.random.default_rng(n).exponential(size=n)
    for q in (1, 25, 50, 90, 99, 99.9, 100):
        got = nearest_rank(values, q)
        assert got in values
        assert got == np.percentile(values, q, method="inverted_cdf")
