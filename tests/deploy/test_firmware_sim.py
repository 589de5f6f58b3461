"""The deployed image on the simulated ATmega328P (firmware/sim), driven by gflow.deploy.board:
the tick at 1 kHz from Timer2, the ADC read into gf_tick, its duties on the pins, the stream,
parameters set between ticks, and every way to stop (command, disconnect, a silent host, the
watchdog) leaving every PWM pin at 0.

The echo fixture (fixtures/echo) writes A0's count x slot 0 / 4 to D9 and slot 1 to D10, and
logs t, the count and both duties. Runs are a few tenths of a simulated second, in real time
where the host's timing matters.
"""

from __future__ import annotations

import csv
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent / "fixtures"))
import deployed_sim as ds  # noqa: E402

from gflow.deploy.board import CMD_DISCONNECT, BoardError, DeployedBoard  # noqa: E402

pytestmark = pytest.mark.avr


def echo_duty(count: int, gain: float) -> int:
    """The fixture's duty: round-half-up of count * gain / 4, clipped to 0..255 (in float32)."""
    x = np.float32(count) * np.float32(gain) / np.float32(4)
    return int(min(255, max(0, np.floor(x + np.float32(0.5))))) if x > 0 else 0


@pytest.fixture
def chip(tmp_path):
    """chip(image=None, **SimulatedNano options) -> (simulated chip, board session); both closed after."""
    ds.require_avr()
    opened = []

    def start(image=None, **options):
        image = image or ds.echo_image()
        options.setdefault("adc", {0: 2.5})
        options.setdefault("pwm_csv", tmp_path / f"pwm{len(opened)}.csv")
        options.setdefault("stderr_path", tmp_path / f"harness{len(opened)}.log")
        sim = ds.simnano.SimulatedNano(elf=image.elf, **options).start()
        board = DeployedBoard.open(sim.port)
        opened.append((sim, board))
        return sim, board

    yield start
    for sim, board in opened:
        board.close()
        sim.stop()


def collect(board, seconds: float) -> list:
    rows, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        time.sleep(0.02)
        rows += board.rows()
    return rows + board.rows()


def test_it_names_itself_and_its_model(chip):
    image = ds.echo_image()
    sim, board = chip(image)
    name, model_id = board.identify()
    assert name == f"Arduino Nano 328 (gflow deployed 1 {image.model_id})" and model_id == image.model_id
    info = board.model_info()
    assert (info.rate_hz, info.n_adc, info.n_pwm, info.n_param, info.n_log) == (1000, 1, 2, 3, 4)
    assert info.adc_channels == (0,) and info.pwm_pins == (9, 10) and info.model_id == image.model_id
    st = board.status()
    assert st.state == "idle" and st.ticks == 0
    assert set(sim.wait_duties({9: 0, 10: 0}).values()) == {0}


def test_every_tick_streams_and_echoes_the_adc_to_the_pins(chip):
    sim, board = chip(adc={0: 2.5})
    board.start()
    rows = collect(board, 0.3)
    ticks = np.array([k for k, _ in rows])
    # every tick streamed in order from tick 0 (the board's own count of dropped rows is 0, below);
    # the simulator's pty may lose a frame when this host is descheduled (a loaded machine), so
    # the rows that arrive are almost all of them, not always every one
    assert ticks[0] == 0 and np.all(np.diff(ticks) >= 1) and len(ticks) >= 0.95 * (ticks[-1] + 1)
    values = np.array([v for _, v in rows], dtype=np.float32)
    assert np.array_equal(values[:, 0], np.float32(ticks) / np.float32(1000))  # t = k / rate, in float32
    count = ds.counts_for(2.5)
    assert set(values[:, 1]) == {count}
    assert set(values[:, 2]) == {echo_duty(count, 1.0)} and set(values[:, 3]) == {0}
    assert sim.wait_duties({9: echo_duty(count, 1.0), 10: 0})[9] == echo_duty(count, 1.0)
    sim.set_adc(0, 1.0)
    time.sleep(0.1)
    rows = collect(board, 0.05)
    assert rows[-1][1][1] == ds.counts_for(1.0) and rows[-1][1][2] == echo_duty(ds.counts_for(1.0), 1.0)
    assert sim.wait_duties({9: echo_duty(ds.counts_for(1.0), 1.0)})[9] == echo_duty(ds.counts_for(1.0), 1.0)
    st = board.status()
    assert st.state == "running" and st.overruns == 0 and st.rows_dropped == 0
    assert st.adc_late < st.ticks  # ticks that waited for a conversion started on time (most need not)


def test_parameters_in_one_frame_change_on_the_same_tick(chip):
    sim, board = chip(adc={0: 2.5})
    board.start()
    collect(board, 0.1)
    board.set_params({0: 0.5, 1: 77.0})
    rows = collect(board, 0.1)
    count = ds.counts_for(2.5)
    new = [i for i, (_, v) in enumerate(rows) if v[3] == 77.0]
    assert new, "slot 1 never reached the pins' log"
    first = new[0]
    assert rows[first][1][2] == echo_duty(count, 0.5)              # both slots in the same tick
    assert first == 0 or (rows[first - 1][1][2], rows[first - 1][1][3]) == (echo_duty(count, 1.0), 0.0)
    assert board.get_params(0, 2) == (0.5, 77.0)
    seen = sim.wait_duties({9: echo_duty(count, 0.5), 10: 77})
    assert (seen[9], seen[10]) == (echo_duty(count, 0.5), 77)
    with pytest.raises(BoardError, match="bad arguments"):
        board.set_params({3: 1.0})                                # no slot 3: nothing applied
    with pytest.raises(BoardError, match="bad arguments"):
        board.set_params({0: float("nan")})
    assert board.get_params(0, 2) == (0.5, 77.0)


def test_a_start_keeps_the_parameters_the_host_set(chip):
    sim, board = chip(adc={0: 2.5})
    board.set_params({1: 33.0})
    board.start()
    rows = collect(board, 0.05)
    assert rows[0][0] == 0 and {v[3] for _, v in rows} == {33.0}


@pytest.mark.parametrize("how", ["stop", "disconnect"])
def test_stop_and_disconnect_set_every_output_to_zero(chip, how):
    sim, board = chip(adc={0: 2.5})
    board.set_params({1: 50.0})
    board.start()
    assert sim.wait_duties({9: echo_duty(ds.counts_for(2.5), 1.0), 10: 50})[10] == 50
    if how == "stop":
        assert board.stop() > 0
    else:
        board.request(CMD_DISCONNECT)
    assert set(sim.wait_duties({9: 0, 10: 0}).values()) == {0}
    assert board.status().state == "stopped by the host"
    board.rows()
    assert collect(board, 0.05) == []


def test_a_silent_host_stops_the_board_when_the_entry_says_stop(chip):
    sim, board = chip(adc={0: 2.5})
    board.set_params({1: 50.0})
    board.start(silence_ms=200, on_silent="stop")
    assert sim.wait_duties({10: 50})[10] == 50
    board.close(stop=False)                                   # the host dies: nothing more comes
    assert set(sim.wait_duties({9: 0, 10: 0}, timeout_s=3.0).values()) == {0}
    with DeployedBoard.open(sim.port) as again:
        st = again.status()
        # it regulated for the 200 ms from the start frame, less the start's own set-up (a conversion,
        # the timer's reset): 200 ticks at 1 kHz, give or take the tick in which the timeout fell
        assert st.state == "stopped: the host fell silent" and st.ticks >= 198


def test_a_silent_host_leaves_the_loop_running_when_the_entry_says_keep(chip):
    sim, board = chip(adc={0: 2.5}, record_period_s=0.01)
    board.set_params({1: 50.0})
    board.start(silence_ms=200, on_silent="keep")
    board.close(stop=False)
    t0 = sim.pwm_rows()[-1]["t_s"]
    deadline = time.monotonic() + 10
    while sim.pwm_rows()[-1]["t_s"] < t0 + 0.5 and time.monotonic() < deadline:   # 0.5 s of the chip's time
        time.sleep(0.05)
    with DeployedBoard.open(sim.port) as again:
        st = again.status()
        assert st.state == "running" and st.ticks >= 450
        assert sim.duties()[10] == 50
    assert set(sim.wait_duties({9: 0, 10: 0}).values()) == {0}     # the session's end stopped it


def test_the_watchdog_resets_a_stuck_loop_into_the_safe_state(chip):
    sim, board = chip(adc={0: 2.5})
    board.set_params({1: 50.0})
    board.start()
    assert sim.wait_duties({10: 50})[10] == 50
    board.stall()
    assert sim.wait_for("RESET", 3.0).startswith("RESET watchdog")
    assert set(sim.wait_duties({9: 0, 10: 0}).values()) == {0}
    st = board.status()
    assert st.state == "idle" and st.watchdog_reset and st.ticks == 0


def test_timer2_pins_are_refused(chip):
    sim, board = chip(ds.echo_image(pin_a=3))
    with pytest.raises(BoardError, match="D3 and D11"):
        board.start()
    assert board.status().state == "idle" and set(sim.duties().values()) == {0}


def test_a_rate_timer2_cannot_make_is_refused(chip):
    sim, board = chip(ds.echo_image(rate_hz=7))
    with pytest.raises(BoardError, match="cannot make exactly"):
        board.start()


def test_a_row_every_dth_tick(chip):
    sim, board = chip()
    board.start(decimation=5)
    ticks = [k for k, _ in collect(board, 0.2)]
    assert ticks[0] == 0 and set(np.diff(ticks)) == {5}


@pytest.mark.parametrize("rate", [100, 500, 2000])
def test_other_rates_tick_exactly(chip, tmp_path, rate):
    csv = tmp_path / "ticks.csv"
    sim, board = chip(ds.echo_image(rate_hz=rate), speed=0, extra_args=("--tick-csv", str(csv)))
    board.start()
    time.sleep(0.3)
    board.stop()
    sim.stop()
    due = np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2)[:, 0]
    period = 16_000_000 // rate
    # simavr raises a compare match after the instruction running then (at most 5 cycles): no drift
    assert len(due) > 10 and np.all(np.abs(np.diff(due) - period) <= 5)
    assert abs(due[-1] - due[0] - (len(due) - 1) * period) <= 5


def test_the_tick_cycles_agree_with_the_simulator(chip):
    sim, board = chip()
    board.start()
    collect(board, 0.2)
    board.stop()
    st = board.status()              # the figures of every tick until the stop
    sim.stop()
    line = next(ln for ln in sim.lines if ln.startswith("TICKS"))
    f = {k: float(v) for k, v in (kv.split("=") for kv in line.split()[1:])}
    assert f["n"] >= st.ticks and f["min"] <= f["mean"] <= f["max"] < 16000
    # the board reads Timer2 (64 cycles a count) a few instructions before its end mark
    assert f["max"] - 2 * 64 <= st.max_tick_cycles <= f["max"]
    assert st.overruns == 0


def test_garbage_on_the_wire_is_ignored(chip):
    sim, board = chip()
    board.port.write(bytes([0x00, 0x13, 0xFF, 0x03, 0x01]))        # no frame: flushed, no answer
    time.sleep(0.15)
    assert board.identify()[0].startswith("Arduino Nano 328 (gflow deployed 1 ")


def test_a_tick_longer_than_its_period_starves_the_loop_and_the_watchdog_resets_it(chip):
    sim, board = chip(adc={0: 2.5})
    board.set_params({1: 50.0})
    board.start()
    assert sim.wait_duties({10: 50})[10] == 50
    board.set_params({2: 2000.0})                 # about 1.5 ms a tick at 1 kHz: every tick late
    assert sim.wait_for("RESET", 3.0).startswith("RESET watchdog")
    assert set(sim.wait_duties({9: 0, 10: 0}).values()) == {0}
    st = board.status()
    assert st.state == "idle" and st.watchdog_reset


def test_a_long_tick_at_a_divided_rate_keeps_the_rate_and_is_timed_right(chip, tmp_path):
    """100 Hz is 1 kHz / 10: a 1.5 ms tick spans two base periods, whose interrupts it lets in."""
    csv = tmp_path / "ticks.csv"
    sim, board = chip(ds.echo_image(rate_hz=100), speed=0, extra_args=("--tick-csv", str(csv)))
    board.set_params({2: 2000.0})
    board.start()
    time.sleep(0.5)
    board.stop()
    st = board.status()
    sim.stop()
    ticks = np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2)
    due, cycles = ticks[:, 0], ticks[:, 2]
    assert len(due) > 10 and np.all(np.abs(np.diff(due) - 160_000) <= 5)
    assert np.all(cycles > 16_000) and st.overruns == 0
    # the board counts whole Timer2 counts (64 cycles, the prescaler's phase unseen) up to its last read of
    # TCNT2; the harness from the compare match to the end mark, some instructions later (131 seen)
    assert cycles.max() - 3 * 64 <= st.max_tick_cycles <= cycles.max()


@pytest.mark.parametrize("pin_a", [9, 5])
def test_full_and_zero_duties_on_the_compare_registers_and_on_analogwrite(chip, pin_a):
    """D9/D10 are written straight into Timer1's compare registers, their outputs connected for the
    whole run (0 and 255 as the compare's constant low and high); D5 keeps analogWrite. Every duty,
    0 and 255 included, shows on the pins, and a stop leaves them all at 0."""
    sim, board = chip(ds.echo_image(pin_a=pin_a), adc={0: 2.5})
    count = ds.counts_for(2.5)
    board.set_params({0: 4.0, 1: 255.0})                       # count x 4 / 4 clips at 255
    board.start()
    assert echo_duty(count, 4.0) == 255
    for gain, d10 in ((4.0, 255.0), (0.0, 0.0), (1.0, 128.0), (4.0, 0.0), (0.0, 255.0)):
        board.set_params({0: gain, 1: d10})
        want = {pin_a: echo_duty(count, gain), 10: int(d10)}
        assert sim.wait_duties(want) == {**sim.duties(), **want}
    board.stop()
    assert set(sim.wait_duties({pin_a: 0, 10: 0}).values()) == {0}
    board.start()                                              # a second run starts from 0 again
    assert sim.wait_duties({pin_a: 0, 10: 255})[10] == 255
    board.request(CMD_DISCONNECT)
    assert set(sim.wait_duties({pin_a: 0, 10: 0}).values()) == {0}


@pytest.mark.parametrize("wave", [False, True])
def test_the_beam_sees_the_duty_or_timer1s_waveform_with_the_same_mean(chip, tmp_path, wave):
    """D10 at duty 100 drives the beam backward: by default the coil sees 12 V * 100/255 from the write;
    with --pwm-wave it sees Timer1's phase-correct waveform (0 or -12 V, the edges at the compare
    matches), whose mean is the same: the beam rests at the DC gain's deflection either way (its
    337.5/(s^2 + 8.1 s + 5994) leaves a 3.9 kHz ripple of about 1e-5 mm)."""
    csv_path = tmp_path / "beam.csv"
    sim, board = chip(beam=True, adc=None, pwm_csv=csv_path, record_period_s=1e-4, speed=0,
                      extra_args=("--pwm-wave",) if wave else ())
    board.set_params({0: 0.0, 1: 100.0})  # D9 = 0, D10 = 100
    board.start()
    t0 = sim.wait_duties({10: 100}) and sim.pwm_rows()[-1]["t_s"]
    deadline = time.monotonic() + 30
    while sim.pwm_rows()[-1]["t_s"] < t0 + 2.5 and time.monotonic() < deadline:  # the chip's time
        time.sleep(0.2)
    board.close()
    sim.stop()
    with open(csv_path, newline="") as f:
        rows = [r for r in csv.DictReader(f) if None not in r.values()]
    t = np.array([float(r["t_s"]) for r in rows])
    y = np.array([float(r["y_mm"]) for r in rows])
    coil = np.array([float(r["coil_v"]) for r in rows])
    window = (t > t0 + 2.0) & (t < t0 + 2.4)  # the beam's ringing (time constant 0.25 s) died down
    assert window.sum() > 100
    rest = -337.5 / 5994.0 * 12.0 * 100 / 255
    assert abs(float(np.mean(y[window])) - rest) < 2e-4
    seen = set(np.round(coil[window], 3))
    assert seen == ({0.0, -12.0} if wave else {round(-12.0 * 100 / 255, 3)})
