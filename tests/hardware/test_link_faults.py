"""Every fault the virtual Nano injects ends in the documented recovery or error, within bounded time."""

from __future__ import annotations

import os
import time
import tty

import pytest

from gflow.errors import DeviceTimeout, HardwareError
from gflow.hardware import linx
from gflow.hardware.client import RETRY_GAP_S, LinxClient
from gflow.hardware.plants import FixedPlant
from gflow.hardware.transport import E_PORT_LOST
from gflow.hardware.virtual_nano import Faults, VirtualNano

TIMEOUT_S = 0.25
RETRIES = 2
WORST_CASE_S = (1 + RETRIES) * (TIMEOUT_S + RETRY_GAP_S) + 0.3


@pytest.mark.parametrize("direction", ["rx", "tx"])
def test_a_dropped_byte_is_recovered_by_a_retry(nano, board, direction):
    board.drop_next(1, direction)
    assert nano.exchange([0], pwm={9: 5}) == [512]
    assert nano.stats.retries == 1
    if direction == "rx":       # the start byte was lost: the rest is garbage taken two at a time
        assert board.stats["bad_start"] >= 1
        # the board said nothing: one resend after silence, early where the round trips so far
        # allow (4 x the recent worst, at least 50 ms), else after the timeout
        assert nano.stats.timeouts + nano.stats.early_resends == 1
    else:                       # the answer lost its start byte: garbage, resent at once
        assert nano.stats.timeouts == 0 and nano.stats.fast_resends == 1


@pytest.mark.parametrize("stray", [b"\x00", b"\xff\x0e\x00\x01\x00", b"\x00\x00\x00"])
def test_stray_bytes_on_the_line_are_recovered_from(nano, board, stray):
    nano._port.write(stray)           # a half frame or noise the board takes as a frame start
    assert nano.exchange([0], pwm={9: 5}) == [512]
    assert nano.exchange([0], pwm={9: 6}) == [512]


def test_a_corrupted_command_is_silently_dropped_and_retried(nano, board):
    board.corrupt_next(1, "rx")
    assert nano.analog_read([1]) == [1023]
    assert nano.stats.retries == 1
    assert board.stats["bad_checksum"] + board.stats["bad_start"] + board.stats["bad_size"] >= 1


def test_a_corrupted_answer_is_rejected_and_retried(nano, board):
    board.corrupt_next(1, "tx")
    assert nano.analog_read([0]) == [512]
    assert nano.stats.retries == 1
    assert nano.stats.rejected >= 1 or nano.stats.timeouts == 1


def test_random_byte_faults_are_survived(listen):
    faults = Faults(drop_rate=0.004, corrupt_rate=0.004, seed=11)
    with VirtualNano(listen=listen, baud=115200, latency_ms=0.0, plant=FixedPlant({0: 300}), faults=faults) as board:
        with LinxClient.open(board.url, 115200, negotiate_baud=False, timeout_s=0.15, retries=4) as nano:
            for _ in range(40):
                assert nano.exchange([0], pwm={9: 3}) == [300]
        assert board.stats["dropped"] + board.stats["corrupted"] > 0


def test_a_short_stall_is_ridden_out(nano, board):
    board.stall(TIMEOUT_S + 0.1)
    assert nano.analog_read([0]) == [512]
    assert nano.stats.retries >= 1


def test_a_stall_longer_than_the_retries_ends_in_device_timeout(nano, board):
    board.stall(5.0)
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeout) as info:
        nano.analog_read([0])
    elapsed = time.monotonic() - t0
    assert elapsed < WORST_CASE_S
    assert elapsed >= (1 + RETRIES) * TIMEOUT_S
    message = str(info.value)
    assert info.value.device == "nano" and "analog read (0x0064)" in message
    assert f"after {1 + RETRIES} attempts of {TIMEOUT_S:g} s" in message and board.url in message


def test_an_unplugged_board_ends_in_hardware_error_promptly(nano, board):
    board.disconnect(after_s=0.05)
    t0 = time.monotonic()
    with pytest.raises(HardwareError) as info:
        while time.monotonic() - t0 < 5.0:
            nano.exchange([0], pwm={9: 1})
    assert time.monotonic() - t0 < 0.05 + WORST_CASE_S
    assert info.value.code == E_PORT_LOST and "lost the link" in str(info.value)
    with pytest.raises(HardwareError, match="lost earlier"):
        nano.sync()
    nano.close()                                  # no disconnect frame to a board that is gone; no hang


def test_a_scheduled_disconnect_fault(listen):
    with VirtualNano(listen=listen, baud=115200, latency_ms=0.0, plant=FixedPlant(),
                     faults=Faults(disconnect_after_s=0.3)) as board:
        with LinxClient.open(board.url, 115200, negotiate_baud=False, timeout_s=TIMEOUT_S, retries=RETRIES) as nano:
            t0 = time.monotonic()
            with pytest.raises(HardwareError):
                while time.monotonic() - t0 < 5.0:
                    nano.sync()
            assert time.monotonic() - t0 < 0.3 + WORST_CASE_S
        assert board.unplugged.is_set()


def test_a_silent_port_fails_the_session_open_with_a_hint():
    master, slave = os.openpty()           # a port with nothing behind it
    tty.setraw(slave)
    try:
        t0 = time.monotonic()
        with pytest.raises(DeviceTimeout) as info:
            LinxClient.open(os.ttyname(slave), 9600, timeout_s=0.15, retries=1, name="rig")
        assert time.monotonic() - t0 < 2 * (0.15 + RETRY_GAP_S) + 0.3
        assert "no LINX board answers" in str(info.value) and "device 'rig'" in str(info.value)
    finally:
        os.close(master)
        os.close(slave)


def test_a_lost_set_baud_answer_is_recovered_at_the_new_rate():
    with VirtualNano(listen="pty", baud=9600, latency_ms=0.0, plant=FixedPlant()) as board:
        port_client = LinxClient.open(board.url, 9600, negotiate_baud=False, timeout_s=TIMEOUT_S, retries=RETRIES)
        with port_client as nano:
            board.drop_next(6, "tx")            # the whole status answer of set baud
            nano.set_baud(115200)
            assert nano.baud == 115200 and board.baud == 115200
            nano.sync()


def test_a_board_that_keeps_asking_for_resends_times_out(nano, board, monkeypatch):
    monkeypatch.setitem(board._handlers, linx.CMD_SYNC, lambda args, t: (linx.STATUS_RESEND, b"", 0.0))
    with pytest.raises(DeviceTimeout, match="resend"):
        nano.sync()
    assert nano.stats.resends == 1 + RETRIES
