"""gflow against a Nano with stock LINX firmware: no custom command ever sent, no RAM leaked, six sessions in a row on one board."""

from __future__ import annotations

import pytest

from gflow.cli import main
from gflow.errors import DeviceTimeout
from gflow.hardware import linx
from gflow.hardware.client import LinxClient
from gflow.hardware.plants import FixedPlant
from gflow.hardware.stock_linx import START_COST_BYTES
from gflow.hardware.virtual_nano import VirtualNano

RIG = "diagrams/maglev_pid_rig.yaml"
SESSIONS = 6


def custom_commands(board) -> list[int]:
    return [cmd.cmd for _, cmd in board.frames if cmd.cmd >= linx.CMD_CUSTOM_FIRST]


def test_six_runs_in_a_row_on_one_stock_board_open_run_and_zero(capsys):
    with VirtualNano(listen="pty", baud=9600, latency_ms=1.0, firmware="stock") as board:   # a pty: no reset
        for session in range(SESSIONS):
            rc = main(["run", RIG, "--target", "hardware", "--device", f"nano={board.url}", "--stop", "0.2"])
            out = capsys.readouterr().out
            assert rc == 0, f"session {session + 1}: {out}"
            assert "every output set to 0" in out
            assert set(board.last_pwm.values()) == {0}, f"session {session + 1} left {board.last_pwm}"
            assert board.baud == 9600               # set back without restarting the listener
            assert not board.silent
        assert custom_commands(board) == []
        assert linx.CMD_DISCONNECT not in [cmd.cmd for _, cmd in board.frames]
        assert board.stats["restarts"] == 0 and board.stats["listener_starts"] == 1
        assert board.heap.used == START_COST_BYTES          # the buffers of the power-on start only
        assert sum(1 for _, cmd in board.frames if cmd.cmd == linx.CMD_SET_BAUD) == 2 * SESSIONS
        assert main(["device", "info", board.url]) == 0
        out = capsys.readouterr().out
        assert "stock LINX" in out and "Arduino Nano 328" in out and "not used (plain LINX" in out
        assert custom_commands(board) == [] and board.stats["listener_starts"] == 1


def test_a_client_that_disconnects_exhausts_a_stock_board_in_four_sessions():
    """What the sessions above avoid: LINX's disconnect restarts the listener, which leaks."""
    with VirtualNano(listen="pty", baud=9600, latency_ms=0.0, plant=FixedPlant(), firmware="stock") as board:
        fits = board.heap.starts_that_fit
        assert fits == 4
        for _ in range(fits):
            with LinxClient.open(board.url, negotiate_baud=False, timeout_s=0.2, retries=1) as nano:
                nano.disconnect()
        assert board.silent
        with pytest.raises(DeviceTimeout, match="no LINX board answers"):
            LinxClient.open(board.url, negotiate_baud=False, timeout_s=0.1, retries=0)
        board.reset()
        with LinxClient.open(board.url, negotiate_baud=False, timeout_s=0.2) as nano:
            assert nano.firmware == "stock LINX"


def test_gflow_firmware_is_disconnected_as_labview_does(fixed_plant):
    with VirtualNano(listen="pty", baud=9600, latency_ms=0.0, plant=fixed_plant, firmware="gflow") as board:
        for _ in range(SESSIONS):
            with LinxClient.open(board.url, negotiate_baud=False, timeout_s=0.2) as nano:
                assert nano.exchange_supported is True
                assert nano.exchange([0], pwm={9: 7, 10: 0}) == [512]
                assert nano.safe_zero([9, 10]) == "pwm"
        assert [cmd.cmd for _, cmd in board.frames].count(linx.CMD_DISCONNECT) == SESSIONS
        assert not board.silent and board.stats["restarts"] == 0


def test_forcing_the_custom_command_on_a_stock_board_restarts_it(fixed_plant):
    """Why the default asks the device name first: the stock board's answer to 0xFC00."""
    with VirtualNano(listen="pty", baud=9600, latency_ms=0.0, plant=fixed_plant, firmware="stock") as board:
        with LinxClient.open(board.url, negotiate_baud=False, timeout_s=0.3, retries=0,
                             custom_command="force") as nano:
            nano.pwm_set({9: 90, 10: 0})
            with pytest.raises(DeviceTimeout):
                nano.exchange([0], pwm={9: 100, 10: 0})
        # no answer, a restart for each 0xFC00 sent (the attempt and an early resend), the coil left on
        assert board.stats["restarts"] == 1 + nano.stats.early_resends >= 1
        assert board.last_pwm[9] == 90


def test_custom_command_modes():
    with pytest.raises(ValueError, match="True, False or 'force'"):
        LinxClient(None, custom_command="auto")
    with VirtualNano(listen="pty", baud=9600, latency_ms=0.0, firmware="gflow") as board:
        with LinxClient.open(board.url, negotiate_baud=False, custom_command=False) as nano:
            assert nano.exchange_supported is False and nano.firmware == "gflow 1"
            nano.exchange([0], pwm={9: 1})
        assert custom_commands(board) == []


def test_safe_zero_writes_the_pins_low_where_pwm_0_is_refused(fixed_plant):
    with VirtualNano(listen="pty", baud=9600, latency_ms=0.0, plant=fixed_plant, firmware="stock") as board:
        with LinxClient.open(board.url, negotiate_baud=False, timeout_s=0.2) as nano:
            nano.pwm_set({9: 120, 10: 0})
            assert nano.safe_zero([9, 10]) == "pwm" and board.last_pwm[9] == 0
            nano.pwm_set({9: 120, 10: 0})
            board.faults.refuse_pwm = linx.STATUS_UNKNOWN_ERROR
            assert nano.safe_zero([9, 10]) == "digital"
            assert board.last_pwm[9] == 0 and board.last_pwm[10] == 0
            assert board.digital_out == {9: 0, 10: 0}
            assert [cmd.cmd for _, cmd in board.frames][-2:] == [linx.CMD_PWM_SET_DUTY, linx.CMD_DIGITAL_WRITE]


class LeftAtBaud:
    """A port to a board that did not reset on open and answers only at `board_baud` (a stock
    board an earlier session left at 115200): frames sent at another rate reach it as garbage."""

    def __init__(self, board_baud: int):
        self.board_baud, self.baudrate, self.timeout, self.port = board_baud, 9600, 0.1, "/dev/fake"
        self.pending = b""
        self.answers = {linx.CMD_SYNC: b"", linx.CMD_GET_API_VERSION: b"\x03\x00\x00",
                        linx.CMD_GET_MAX_BAUD: linx.encode_u32(115200), linx.CMD_GET_DEVICE_ID: b"\x02\x05",
                        linx.CMD_GET_DEVICE_NAME: b"Arduino Nano 328\x00",
                        linx.CMD_GET_AI_REFERENCE: linx.encode_u32(5_000_000)}

    def write(self, frame):
        if self.baudrate != self.board_baud:
            return                                   # garbage to the board: flushed, unanswered
        cmd = linx.parse_command(frame)
        data = self.answers.get(cmd.cmd, bytes(range(4)))
        self.pending += linx.build_response(cmd.packet, 0, data)

    def read(self, n):
        out, self.pending = self.pending[:n], self.pending[n:]
        return out

    def reset_input_buffer(self):
        self.pending = b""

    def flush(self):
        pass

    def close(self):
        pass


def test_a_board_left_at_115200_by_an_earlier_session_is_found_there():
    port = LeftAtBaud(115200)
    nano = LinxClient(port, timeout_s=0.05, retries=0)
    nano._start_session(0.0, True)
    assert nano.baud == 115200 and port.baudrate == 115200 and nano.firmware == "stock LINX"
    port = LeftAtBaud(57600)
    nano = LinxClient(port, timeout_s=0.05, retries=0)
    with pytest.raises(DeviceTimeout, match="at 9600 or 115200 baud"):
        nano._start_session(0.0, True)
    assert port.baudrate == 9600                    # left where it was opened
