"""The LINX client against the virtual Nano over a pty and over TCP: session, I/O, the custom command and its fallback."""

from __future__ import annotations

import time

import pytest

from gflow.errors import HardwareError, LinxProtocolError, LinxStatusError
from gflow.hardware import linx
from gflow.hardware.client import LinxClient
from gflow.hardware.plants import BeamPlant, FixedPlant
from gflow.hardware.virtual_nano import VirtualNano

FAST_BAUD = 115200
FAST_LATENCY_MS = 0.2
TIMEOUT_S = 0.25        # as in conftest.py
RETRIES = 2


def open_client(board, **kw):
    kw = {"negotiate_baud": False, "timeout_s": TIMEOUT_S, "retries": RETRIES, **kw}
    return LinxClient.open(board.url, board.baud, **kw)


def test_session_opens_like_labview_and_negotiates_9600_to_115200(listen):
    with VirtualNano(listen=listen, baud=9600, latency_ms=FAST_LATENCY_MS, plant=FixedPlant()) as board:
        t0 = time.monotonic()
        nano = LinxClient.open(board.url, 9600, timeout_s=TIMEOUT_S)
        assert time.monotonic() - t0 >= 1.0          # set-baud: the board waits 1 s before answering
        info = nano.info
        assert info.device_id == (2, 5) and info.api_version == (3, 0, 0)
        assert info.name == linx.GFLOW_NANO_NAME and info.ai_reference_uv == 5_000_000
        assert info.firmware == "gflow 1" and nano.gflow_version == 1
        assert info.max_baud == 115200 and info.baud == 115200
        assert info.channels == {"dio": tuple(range(14)), "ai": tuple(range(8)), "ao": (),
                                 "pwm": (3, 5, 6, 9, 10, 11)}
        assert info.exchange_supported is True
        assert board.baud == 115200 and nano.baud == 115200 and nano._port.baudrate == 115200
        sent = [cmd.cmd for _, cmd in board.frames]
        assert sent[:4] == [linx.CMD_SYNC, linx.CMD_GET_API_VERSION, linx.CMD_GET_MAX_BAUD, linx.CMD_SET_BAUD]
        assert sent[4] == linx.CMD_SYNC                     # synced again at the new rate
        nano.sync()
        nano.close()
        assert board.baud == 9600                           # disconnect: the listener restarts at 9600
        assert board.frames[-1][1].cmd == linx.CMD_DISCONNECT
        nano.close()                                        # twice is fine
        with pytest.raises(HardwareError, match="closed"):
            nano.sync()


def test_a_baud_override_and_no_negotiation(listen):
    with VirtualNano(listen=listen, baud=9600, latency_ms=0.0, plant=FixedPlant()) as board:
        with LinxClient.open(board.url, 9600, negotiate_baud=False) as nano:
            assert nano.baud == 9600 and board.baud == 9600
            assert linx.CMD_SET_BAUD not in [cmd.cmd for _, cmd in board.frames]
        with pytest.raises(HardwareError, match="exceeds the board's maximum 115200"):
            LinxClient.open(board.url, 9600, negotiate_baud=230400)


def test_system_queries(nano):
    assert nano.device_id() == (2, 5)
    assert nano.api_version() == (3, 0, 0)
    assert nano.max_baud() == 115200
    assert nano.device_name() == "Arduino Nano 328 (gflow 1)"
    assert nano.ai_reference_uv() == 5_000_000
    assert nano.channels("pwm") == [3, 5, 6, 9, 10, 11]
    assert nano.channels("uart") == [0] and nano.channels("can") == []
    with pytest.raises(ValueError, match="did you mean 'pwm'"):
        nano.channels("pwn")


def test_analog_read_counts_and_volts(nano, fixed_plant):
    assert nano.analog_read([0]) == [512]
    assert nano.analog_read([2, 0, 1]) == [1, 512, 1023]
    assert nano.analog_read_volts([0]) == [pytest.approx(512 * 5.0 / 1023)]
    assert nano.analog_read_volts([0], divisor=1024) == [pytest.approx(2.5)]
    with pytest.raises(ValueError, match="1023 or 1024"):
        nano.analog_read_volts([0], divisor=1000)
    fixed_plant.counts[3] = 77
    assert nano.analog_read([3]) == [77]


def test_analog_read_of_the_beam_at_rest_and_driven():
    with VirtualNano(listen="pty", baud=FAST_BAUD, latency_ms=0.0, plant=BeamPlant()) as board:
        with open_client(board) as nano:
            assert nano.analog_read([0]) == [450]          # y = 1.0 mm -> 2.2 V -> 450
            nano.pwm_set({9: 255, 10: 0})                   # +12 V
            time.sleep(1.5)                                 # 6 time constants of the 4.05 1/s envelope
            y = 1.0 + 337.5 / 5994.0 * 12.0
            volts = 2.38 + (y - 1.5) / 0.25 * (2.43 - 2.38)
            assert nano.analog_read([0]) == [round(volts / 5 * 1023)]
            nano.pwm_set({9: 0, 10: 0})
        assert board.pwm_history[-1][1] == {9: 0, 10: 0}


def test_pwm_set_is_one_frame_seen_by_the_board(nano, board):
    nano.pwm_set({9: 200, 10: 0})
    assert board.frames[-1][1].cmd == linx.CMD_PWM_SET_DUTY
    assert board.pwm_history[-1][1] == {9: 200, 10: 0}
    assert board.last_pwm[9] == 200 and board.last_pwm[10] == 0
    n = len(board.frames)
    nano.pwm_set({})                                        # nothing to send
    assert len(board.frames) == n
    with pytest.raises(ValueError, match="0..255"):
        nano.pwm_set({9: 300})


def test_digital_write_and_read(nano, board):
    nano.digital_write({7: 1, 8: 0, 13: True})
    assert board.digital_out == {7: 1, 8: 0, 13: 1}
    assert nano.digital_read([2, 3, 4]) == [1, 0, 1]
    assert nano.digital_read(list(range(2, 12))) == [1, 0, 1] + [0] * 7


def test_channels_the_board_lacks_are_refused_before_sending(nano, board):
    n = len(board.frames)
    with pytest.raises(HardwareError, match=r"7 is not PWM channel.*3, 5, 6, 9, 10, 11") as info:
        nano.pwm_set({9: 10, 7: 10})
    assert info.value.code == "E406" and info.value.device == "nano"
    with pytest.raises(HardwareError, match="9 is not AI channel"):
        nano.analog_read([9])
    with pytest.raises(HardwareError, match="14 is not DIO"):
        nano.digital_write({14: 1})
    assert len(board.frames) == n


def test_unsupported_commands_raise_a_status_error(nano):
    with pytest.raises(LinxStatusError) as info:
        nano.request(linx.CMD_ANALOG_WRITE, b"\x00\x00")
    assert info.value.status == 1
    assert "analog write (0x0065)" in str(info.value) and "function not supported" in str(info.value)


def test_exchange_uses_the_custom_command_in_one_frame(nano, board):
    assert nano.exchange_supported is True
    n = len(board.frames)
    assert nano.exchange([0, 1], pwm={9: 200, 10: 0}) == [512, 1023]
    assert [cmd.cmd for _, cmd in list(board.frames)[n:]] == [linx.CMD_GFLOW_EXCHANGE]
    assert board.pwm_history[-1][1] == {9: 200, 10: 0}
    assert nano.exchange([0]) == [512]
    assert nano.exchange([], pwm={9: 0, 10: 0}) == []
    assert board.last_pwm[9] == 0


def test_exchange_on_stock_firmware_is_plain_linx_and_never_a_custom_command(listen, fixed_plant):
    with VirtualNano(listen=listen, baud=FAST_BAUD, latency_ms=0.0, plant=fixed_plant, firmware="stock") as board:
        with open_client(board) as nano:
            assert nano.exchange_supported is False         # the device name says stock LINX
            assert nano.firmware == "stock LINX" and nano.info.name == "Arduino Nano 328"
            n = len(board.frames)
            assert nano.exchange([0], pwm={9: 128, 10: 0}) == [512]
            assert [cmd.cmd for _, cmd in list(board.frames)[n:]] == [linx.CMD_PWM_SET_DUTY, linx.CMD_ANALOG_READ]
            assert board.pwm_history[-1][1] == {9: 128, 10: 0}
        assert all(cmd.cmd < linx.CMD_CUSTOM_FIRST for _, cmd in board.frames)
        assert board.stats["restarts"] == 0 and board.stats["unsupported"] == 0


def test_a_client_told_not_to_use_the_custom_command_never_sends_it(board):
    with open_client(board, custom_command=False) as nano:
        assert nano.exchange([0], pwm={9: 1}) == [512]
        assert nano.exchange_supported is False
    assert linx.CMD_GFLOW_EXCHANGE not in [cmd.cmd for _, cmd in board.frames]


def test_packet_numbers_are_checked_and_wrap(nano, board):
    board.misnumber_next(1)
    nano.sync()                                     # the misnumbered answer is refused, the retry answered
    assert nano.stats.mismatches == 1 and nano.stats.retries == 1
    board.misnumber_next(1 + RETRIES)                # resent at once: the board answered, so it is listening
    with pytest.raises(LinxProtocolError) as info:
        nano.sync()
    assert info.value.code == linx.E_PACKET and "expected" in str(info.value)
    nano._packet = 0xFFFD
    for _ in range(4):
        nano.sync()
    assert nano._packet == 1
    assert [cmd.packet for _, cmd in list(board.frames)[-4:]] == [0xFFFE, 0xFFFF, 0, 1]


def test_stats_count_frames_and_round_trips(nano):
    before = nano.stats.frames
    for _ in range(5):
        nano.sync()
    s = nano.stats
    assert s.frames == before + 5 and s.rtt_count >= 5
    assert 0 < s.rtt_min_s <= s.rtt_mean_s <= s.rtt_max_s < TIMEOUT_S
    assert s.bytes_out > 0 and s.bytes_in > 0
    assert "frames" in s.summary() and "round trip mean" in s.summary()
