"""gflow's firmware built for the ATmega328P and run in simavr, driven by gflow's LINX client over a pty.

The harness (firmware/sim/harness.c) runs the real ELF at 16 MHz in real time, so the
firmware's 100 ms partial-frame timeout, its 1 s set-baud wait and simavr's UART byte timing
all happen in wall-clock time. Skipped when avr-gcc or simavr is not installed. The
maglev diagram under `gflow run --target hardware` against this board is test_avr_rig.py.
"""

from __future__ import annotations

import time

import pytest
import serial

from gflow.hardware.client import LinxClient
from simnano import RawLinx, linx_command, unpack10

pytestmark = pytest.mark.avr

VREF = 5.0
PWM_PINS = (3, 5, 6, 9, 10, 11)


def counts_for(volts: float) -> float:
    return volts / VREF * 1023


SIM_FRAME_GAP_S = 0.05   # simavr can fall tens of ms behind real time on a loaded machine, mid-answer


def open_client(board, **options) -> "LinxClient":
    options.setdefault("boot_wait_s", 0)
    options.setdefault("negotiate_baud", False)
    options.setdefault("frame_gap_s", SIM_FRAME_GAP_S)
    return LinxClient.open(board.port, **options)


def test_session_at_115200_and_back(sim_nano):
    board = sim_nano(adc={0: 1.75})
    assert board.wait_for("BAUD ", 2.0) == "BAUD 9600 9615"
    with open_client(board, negotiate_baud=True) as nano:
        # The firmware really switched its UART (UBRR0 = 16 with U2X: 117647 baud, +2.1 %).
        assert board.wait_for("BAUD ", 2.0) == "BAUD 115200 117647"
        info = nano.info
        assert nano.baud == 115200
        assert info.device_id == (2, 5)
        assert info.api_version == (3, 0, 0)
        assert info.max_baud == 115200
        assert info.name == "Arduino Nano 328 (gflow 1)"    # how the client tells it from stock LINX
        assert nano.firmware == "gflow 1"
        assert info.ai_reference_uv == 5_000_000
        assert info.channels["dio"] == tuple(range(14))
        assert info.channels["ai"] == tuple(range(8))
        assert info.channels["ao"] == ()
        assert info.channels["pwm"] == PWM_PINS
        assert nano.channels("uart") == [0] and nano.channels("can") == []
        assert info.exchange_supported is True

        counts = nano.exchange([0], pwm={9: 200, 10: 0})
        assert abs(counts[0] - counts_for(1.75)) <= 1
        assert board.wait_duties({9: 200, 10: 0}) == {3: 0, 5: 0, 6: 0, 9: 200, 10: 0, 11: 0}
        assert nano.stats.timeouts == 0 and nano.stats.retries == 0
    # Closing disconnects: the listener restarts at 9600, where a new session finds it.
    assert board.wait_for("BAUD ", 2.0) == "BAUD 9600 9615"
    with open_client(board) as nano:
        assert nano.device_id() == (2, 5)


def test_analog_read_known_voltages(sim_nano):
    volts = {0: 2.5, 1: 1.0, 6: 4.2, 7: 0.0}
    board = sim_nano(adc=volts)
    with open_client(board) as nano:
        counts = nano.analog_read(list(volts))
        for (channel, v), c in zip(volts.items(), counts):
            # simavr converts with floor(mV * 1023 / Vref_mV); the datasheet's ATmega328P
            # with V * 1024 / Vref, up to one count more near full scale.
            assert abs(c - counts_for(v)) <= 1, (channel, v, c)
        (a0,) = nano.analog_read_volts([0], divisor=1023)
        assert abs(a0 - 2.5) <= VREF / 1023

        board.set_adc(0, 3.3)
        deadline = time.monotonic() + 2.0
        while abs(nano.analog_read([0])[0] - counts_for(3.3)) > 1:
            assert time.monotonic() < deadline, "A0 never showed 3.3 V"


def test_pwm_duties_reach_the_pins(sim_nano):
    board = sim_nano()
    with open_client(board) as nano:
        duties = {3: 10, 5: 50, 6: 100, 9: 128, 10: 200, 11: 254}
        nano.pwm_set(duties)
        assert board.wait_duties(duties) == duties
        # 0 and 255 are plain pin levels in analogWrite(): the pins still read as 0 and 255.
        nano.pwm_set({9: 255, 10: 0})
        assert board.wait_duties({9: 255, 10: 0})[9] == 255
        nano.pwm_set({9: 0, 10: 255})
        seen = board.wait_duties({9: 0, 10: 255})
        assert seen == {3: 10, 5: 50, 6: 100, 9: 0, 10: 255, 11: 254}

    # The MDD3A's two inputs change together: one frame, within a millisecond of each other.
    rows = board.pwm_rows()
    pairs = [(r["t_s"], r["d9"], r["d10"]) for r in rows]
    last_forward = max(i for i, (_, a, b) in enumerate(pairs) if (a, b) == (255, 0))
    reversed_at = next(i for i, (_, a, b) in enumerate(pairs) if i > last_forward and (a, b) == (0, 255))
    assert pairs[reversed_at][0] - pairs[last_forward + 1][0] < 1e-3


def test_combined_command_and_plain_linx_agree(sim_nano):
    board = sim_nano(adc={0: 0.93, 1: 2.2})
    with RawLinx(board.port) as raw:
        status, data = raw.request(0xFC00, bytes([2, 0, 1, 2, 9, 10, 77, 0]))
        assert status == 0 and data[0] == 10 and len(data) == 1 + 3
        combined = unpack10(data[1:], 2)
        status, data = raw.request(0x0064, bytes([0, 1]))
        assert status == 0 and data[0] == 10
        assert unpack10(data[1:], 2) == combined
        assert abs(combined[0] - counts_for(0.93)) <= 1 and abs(combined[1] - counts_for(2.2)) <= 1
    assert board.wait_duties({9: 77, 10: 0})[9] == 77


def test_survives_garbage_truncated_and_corrupt_frames(sim_nano):
    board = sim_nano()
    with RawLinx(board.port) as raw:
        assert raw.request(0x0000) == (0, b"")

        raw.serial.write(b"\x00\x13\x37garbage")
        assert raw.read_response(0.3) is None                 # flushed, not answered
        assert raw.request(0x0003) == (0, bytes([2, 5]))

        raw.serial.write(linx_command(0x4242, 0x0064, b"\x00")[:5])   # never completed
        assert raw.read_response(0.3) is None                 # dropped after 100 ms
        assert raw.request(0x0000) == (0, b"")

        corrupt = bytearray(linx_command(0x4343, 0x0000))
        corrupt[-1] ^= 0x5A
        raw.serial.write(corrupt)
        assert raw.read_response(0.3) is None                 # bad checksum: silence
        assert raw.request(0x0000) == (0, b"")

        raw.serial.write(bytes([0xFF, 0x50]) + bytes(30))      # size 80 > 64
        assert raw.read_response(0.3) is None
        assert raw.request(0x0000) == (0, b"")

        for cmd in (0x0065, 0x0080, 0x0081, 0x0082, 0xFC01):
            assert raw.request(cmd)[0] == 1, hex(cmd)
        assert raw.request(0x0083, bytes([1, 4, 9]))[0] == 128   # D4 has no PWM


def test_client_recovers_from_injected_faults(sim_nano):
    board = sim_nano(adc={0: 2.5})
    with open_client(board, timeout_s=0.3) as nano, serial.Serial(board.port, 9600) as injector:
        # A second handle on the same pty puts bytes on the wire between the client's frames.
        injector.write(b"\x55\xaa\x00")
        time.sleep(0.05)
        assert abs(nano.analog_read([0])[0] - counts_for(2.5)) <= 1

        injector.write(linx_command(0x4242, 0x0064, b"\x00")[:5])   # a truncated frame...
        assert abs(nano.analog_read([0])[0] - counts_for(2.5)) <= 1   # ...swallows this request
        assert nano.stats.retries >= 1
        nano.pwm_set({9: 64, 10: 0})
    assert board.wait_duties({9: 64})[9] == 64


def hall_volts(displacement_mm: float) -> float:
    table_mm = [0.25 * i for i in range(13)]
    table_v = [0.93, 0.976, 1.4, 1.9, 2.2, 2.33, 2.38, 2.43, 2.45, 2.46, 2.48, 2.49, 2.51]
    i = min(max(int(displacement_mm / 0.25), 0), 11)
    return table_v[i] + (displacement_mm - table_mm[i]) / 0.25 * (table_v[i + 1] - table_v[i])


def test_beam_plant_follows_the_coil(sim_nano):
    board = sim_nano(beam=True, beam_offset_mm=0.5, record_period_s=0.01)
    with open_client(board) as nano:
        at_rest = nano.analog_read([0])[0]
        assert abs(at_rest - counts_for(hall_volts(0.5))) <= 1  # the operating point

        nano.pwm_set({9: 255, 10: 0})                          # +12 V on the coil
        time.sleep(1.5)                                        # ~6 time constants of 1/4.05 s
        y_ss = 337.5 * 12.0 / 5994.0                           # the beam's DC gain, mm
        assert abs(nano.analog_read([0])[0] - counts_for(hall_volts(0.5 + y_ss))) <= 3
        nano.pwm_set({9: 0, 10: 0})
        assert board.wait_duties({9: 0, 10: 0})[9] == 0

    rows = board.pwm_rows()
    assert max(r["coil_v"] for r in rows) == pytest.approx(12.0)
    peak = max(r["y_mm"] for r in rows)
    assert y_ss < peak < 2.2 * y_ss                            # lightly damped: overshoots, stays bounded


def test_adc_from_a_file_of_time_and_volts(sim_nano, tmp_path):
    steps = tmp_path / "a0.csv"
    steps.write_text("time_s,volts\n0,1.0\n0.4,1.0\n0.4001,4.0\n")
    board = sim_nano(adc_files={0: steps})
    with open_client(board) as nano:
        assert abs(nano.analog_read([0])[0] - counts_for(1.0)) <= 1
        time.sleep(0.6)
        assert abs(nano.analog_read([0])[0] - counts_for(4.0)) <= 1


def test_runs_faster_than_real_time(sim_nano):
    board = sim_nano(adc={0: 2.5}, speed=0)
    with open_client(board, negotiate_baud=True) as nano:
        assert nano.baud == 115200
        assert abs(nano.analog_read([0])[0] - counts_for(2.5)) <= 1
    exit_line = board.stop()
    fields = dict(item.split("=") for item in exit_line.split()[2:])
    assert float(fields["sim_s"]) > float(fields["wall_s"])
