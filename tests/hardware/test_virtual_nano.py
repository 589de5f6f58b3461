"""The virtual Nano at the byte level: it answers the worked frames exactly, and behaves like the firmware on bad input and in time."""

from __future__ import annotations

import time

import pytest

from gflow.hardware import linx
from gflow.hardware.plants import FixedPlant
from gflow.hardware.transport import open_transport
from gflow.hardware.virtual_nano import Faults, VirtualNano, parse_fault

BAUD = 115200


class Raw:
    """A bare port on the board: write frames, read whole answers (or learn there is none)."""

    def __init__(self, url, baud=BAUD):
        self.port = open_transport(url, baud, timeout_s=0.05)
        self.reader = linx.FrameReader()

    def send(self, frame: bytes) -> None:
        self.port.write(frame)

    def answer(self, timeout_s: float = 0.3):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            frame = self.reader.next_frame()
            if frame is not None:
                return frame
            self.reader.feed(self.port.read(self.reader.bytes_needed()))
        return None

    def close(self):
        self.port.close()


@pytest.fixture
def raw(board):
    r = Raw(board.url)
    yield r
    r.close()


def test_the_board_answers_every_worked_frame_byte_for_byte(listen, vectors):
    plant = FixedPlant()
    with VirtualNano(listen=listen, baud=9600, latency_ms=0.0, plant=plant) as board:
        raw = Raw(board.url, 9600)
        try:
            for name, cmd_frame, resp_frame in vectors:
                plant.counts = {0: 1023, 1: 1} if name == "analog_read_a0_a1_1023_1" else {0: 512}
                t0 = time.monotonic()
                raw.send(cmd_frame)
                if name.startswith("set_baud"):
                    raw.port.baudrate = 115200
                got = raw.answer(timeout_s=2.0)
                assert got is not None, f"{name}: no answer"
                assert linx.build_response(*got) == resp_frame, name
                if name.startswith("set_baud"):
                    assert time.monotonic() - t0 >= 1.0 and board.baud == 115200
        finally:
            raw.close()


def test_a_bad_checksum_gets_silence_then_the_board_answers_again(board, raw):
    bad = bytearray(linx.build_command(1, linx.CMD_SYNC))
    bad[-1] ^= 0xFF
    raw.send(bytes(bad))
    assert raw.answer(0.15) is None and board.stats["bad_checksum"] == 1
    raw.send(linx.build_command(2, linx.CMD_SYNC))
    assert raw.answer().packet == 2


def test_a_bad_start_byte_flushes_only_what_has_arrived(board, raw, wait):
    # The listener polls faster than bytes arrive: garbage is flushed as it comes, and a
    # frame right behind it is still on the wire, so it is answered.
    raw.send(b"\x42\x00" + linx.build_command(3, linx.CMD_SYNC))
    assert raw.answer().packet == 3
    assert board.stats["bad_start"] == 1
    # While the board is busy (40 ADC conversions, ~4 ms) garbage and a frame pile up in its
    # buffer: the flush after the bad start byte takes the frame with it.
    raw.send(linx.build_command(4, linx.CMD_ANALOG_READ, bytes(40)))
    time.sleep(0.001)
    raw.send(b"\x42\x00" + linx.build_command(5, linx.CMD_SYNC))
    assert raw.answer().packet == 4
    assert raw.answer(0.15) is None and board.stats["bad_start"] == 2
    raw.send(linx.build_command(6, linx.CMD_SYNC))
    assert raw.answer().packet == 6


def test_oversize_and_undersize_headers_are_dropped(board, raw, wait):
    raw.send(b"\xff\x41")
    assert wait(lambda: board.stats["bad_size"] == 1)
    raw.send(b"\xff\x03")
    assert wait(lambda: board.stats["bad_size"] == 2)
    raw.send(linx.build_command(5, linx.CMD_SYNC))
    assert raw.answer().packet == 5


def test_a_partial_frame_is_dropped_after_100_ms(board, raw, wait):
    frame = linx.build_command(6, linx.CMD_SYNC)
    raw.send(frame[:4])
    time.sleep(0.03)
    raw.send(frame[4:])                     # the rest within 100 ms: one frame
    assert raw.answer().packet == 6
    raw.send(frame[:4])
    assert wait(lambda: board.stats["partial_timeouts"] == 1, timeout_s=0.5)
    raw.send(linx.build_command(7, linx.CMD_SYNC))
    assert raw.answer().packet == 7


@pytest.mark.parametrize("cmd", [linx.CMD_ANALOG_WRITE, linx.CMD_PWM_OPEN, linx.CMD_PWM_SET_MODE,
                                 linx.CMD_PWM_SET_FREQUENCY, 0x0007, 0x1234])
def test_unimplemented_commands_answer_status_1(board, raw, cmd):
    raw.send(linx.build_command(8, cmd, b"\x01\x02"))
    assert raw.answer() == linx.Response(8, linx.STATUS_NOT_SUPPORTED, b"")


@pytest.mark.parametrize("custom", [linx.CMD_GFLOW_EXCHANGE, 0xFC01, 0xFFFF])
def test_stock_firmware_restarts_on_a_custom_command_and_keeps_its_pwm(custom):
    with VirtualNano(listen="pty", baud=9600, latency_ms=0.0, firmware="stock") as board:
        r = Raw(board.url, 9600)
        try:
            r.send(linx.build_command(1, linx.CMD_GET_DEVICE_NAME))
            assert r.answer().data == b"Arduino Nano 328\0"
            r.send(linx.build_command(2, linx.CMD_SET_BAUD, linx.encode_u32(115200)))
            r.port.baudrate = 115200
            assert r.answer(timeout_s=2.0).status == 0 and board.baud == 115200
            r.send(linx.build_command(3, linx.CMD_PWM_SET_DUTY, linx.encode_pwm_duty([9, 10], [200, 0])))
            assert r.answer().status == 0
            r.send(linx.build_command(4, custom, linx.encode_exchange([0], [9], [1])))
            assert r.answer() is None                       # no answer, not status 1
            assert board.stats["restarts"] == 1 and board.baud == 9600
            assert board.last_pwm[9] == 200                 # the timers keep their registers
            assert board.pwm_history[-1][1] == {9: 200, 10: 0}
            r.port.baudrate = 9600
            r.send(linx.build_command(5, linx.CMD_SYNC))
            assert r.answer().packet == 5                   # the restarted sketch listens at 9600
        finally:
            r.close()


def test_gflow_firmware_names_itself_and_answers_other_custom_commands_status_1():
    with VirtualNano(listen="pty", baud=BAUD, latency_ms=0.0, firmware="gflow") as board:
        r = Raw(board.url)
        try:
            r.send(linx.build_command(1, linx.CMD_GET_DEVICE_NAME))
            name = r.answer().data
            assert name == b"Arduino Nano 328 (gflow 1)\0"
            assert linx.gflow_firmware_version(linx.decode_device_name(name)) == 1
            r.send(linx.build_command(2, 0xFC01))
            assert r.answer() == linx.Response(2, linx.STATUS_NOT_SUPPORTED, b"")
            assert board.stats["restarts"] == 0
        finally:
            r.close()


def test_stock_listener_leaks_its_buffers_at_each_disconnect_until_the_board_is_silent():
    from gflow.hardware.stock_linx import START_COST_BYTES, STOCK_HEAP_BYTES
    fits = STOCK_HEAP_BYTES // START_COST_BYTES
    assert fits == 4                                        # power-on + 3 restarts: the 4th disconnect kills it
    with VirtualNano(listen="pty", baud=9600, latency_ms=0.0, firmware="stock") as board:
        r = Raw(board.url, 9600)
        try:
            for n in range(1, fits + 1):
                r.send(linx.build_command(n, linx.CMD_DISCONNECT))
                assert r.answer().status == 0               # answered, then the listener restarts
                assert board.heap.used == min(n + 1, fits) * START_COST_BYTES
                assert board.silent is (n == fits)
            r.send(linx.build_command(9, linx.CMD_SYNC))
            assert r.answer() is None                       # no RAM for buffers: nothing is answered
            assert board.stats["listener_starts"] == fits + 1
            board.reset()                                   # the reset button: RAM as at power-on
            r.send(linx.build_command(10, linx.CMD_SYNC))
            assert r.answer().packet == 10 and board.heap.used == START_COST_BYTES
        finally:
            r.close()
    with VirtualNano(listen="pty", baud=9600, latency_ms=0.0, firmware="gflow") as board:
        r = Raw(board.url, 9600)
        try:
            for n in range(1, 2 * fits):
                r.send(linx.build_command(n, linx.CMD_DISCONNECT))
                assert r.answer().status == 0               # gflow's firmware allocates nothing
            assert not board.silent
        finally:
            r.close()


def test_a_board_refusing_pwm_sets_nothing_and_digital_write_ends_pwm(raw, board):
    raw.send(linx.build_command(1, linx.CMD_PWM_SET_DUTY, linx.encode_pwm_duty([9], [80])))
    assert raw.answer().status == 0 and board.last_pwm[9] == 80
    board.faults.refuse_pwm = linx.STATUS_NOT_SUPPORTED
    raw.send(linx.build_command(2, linx.CMD_PWM_SET_DUTY, linx.encode_pwm_duty([9], [0])))
    assert raw.answer().status == linx.STATUS_NOT_SUPPORTED and board.last_pwm[9] == 80
    raw.send(linx.build_command(3, linx.CMD_DIGITAL_WRITE, linx.encode_digital_write([9], [0])))
    assert raw.answer().status == 0 and board.last_pwm[9] == 0    # digitalWrite LOW: the pin is off


def test_firmware_choices_are_checked():
    with pytest.raises(ValueError, match="firmware must be one of stock, gflow"):
        VirtualNano(firmware="labview")
    with pytest.raises(ValueError, match="contradicts"):
        VirtualNano(firmware="gflow", custom_command=False)
    assert VirtualNano(custom_command=False).firmware == "stock"
    assert VirtualNano().firmware == "gflow"


def test_malformed_arguments_and_missing_pins(board, raw):
    raw.send(linx.build_command(10, linx.CMD_PWM_SET_DUTY, bytes([2, 9])))
    assert raw.answer().status == linx.STATUS_UNKNOWN_ERROR
    raw.send(linx.build_command(11, linx.CMD_DIGITAL_READ, bytes([20])))
    assert raw.answer().status == linx.STATUS_DIGITAL_PIN_MISSING
    raw.send(linx.build_command(12, linx.CMD_ANALOG_READ, bytes([0, 8])))
    assert raw.answer() == linx.Response(12, linx.STATUS_DIGITAL_PIN_MISSING, b"")
    raw.send(linx.build_command(13, linx.CMD_ANALOG_READ, bytes(46)))
    assert raw.answer().status == linx.STATUS_UNKNOWN_ERROR
    raw.send(linx.build_command(14, linx.CMD_PWM_SET_DUTY, linx.encode_pwm_duty([9, 7], [1, 1])))
    assert raw.answer().status == linx.STATUS_DIGITAL_PIN_MISSING
    raw.send(linx.build_command(15, linx.CMD_GFLOW_EXCHANGE, linx.encode_exchange([0], [7], [1])))
    assert raw.answer().status == linx.STATUS_DIGITAL_PIN_MISSING
    assert board.pwm_history == []              # a refused frame changes nothing


def test_pwm_frames_are_recorded(board, raw):
    assert set(board.last_pwm.values()) == {0}
    raw.send(linx.build_command(12, linx.CMD_PWM_SET_DUTY, linx.encode_pwm_duty([9, 10], [200, 0])))
    assert raw.answer().status == 0
    raw.send(linx.build_command(13, linx.CMD_GFLOW_EXCHANGE, linx.encode_exchange([0], [9, 10], [0, 0])))
    assert linx.decode_analog_read(raw.answer().data, 1) == [512]
    assert [frame for _, frame in board.pwm_history] == [{9: 200, 10: 0}, {9: 0, 10: 0}]
    assert board.last_pwm[9] == 0 and board.last_pwm[10] == 0
    assert board.pwm_history[0][0] <= board.pwm_history[1][0]
    assert [cmd.cmd for _, cmd in board.frames] == [linx.CMD_PWM_SET_DUTY, linx.CMD_GFLOW_EXCHANGE]


@pytest.mark.parametrize("baud", [9600, 115200])
def test_round_trips_take_the_modelled_wire_time_and_latency(listen, baud):
    latency_ms = 1.0
    with VirtualNano(listen=listen, baud=baud, latency_ms=latency_ms, plant=FixedPlant()) as board:
        r = Raw(board.url, baud)
        try:
            rtts = []
            for packet in range(1, 8):
                frame = linx.build_command(packet, linx.CMD_ANALOG_READ, b"\x00")
                t0 = time.perf_counter()
                r.send(frame)
                assert r.answer().packet == packet
                rtts.append(time.perf_counter() - t0)
        finally:
            r.close()
    model = linx.wire_time_s(8 + 9, baud) + 2 * latency_ms / 1000 + 104e-6
    assert min(rtts) >= model - 50e-6, "the board answered faster than the wire allows"
    assert min(rtts) < model * 1.1 + 0.5e-3, f"best round trip {min(rtts) * 1e3:.2f} ms, model {model * 1e3:.2f} ms"


def test_fault_strings_parse():
    f = Faults()
    for text in ("drop=0.01", "corrupt=0.5", "stall=2@5", "disconnect=30", "seed=7"):
        parse_fault(text, f)
    assert (f.drop_rate, f.corrupt_rate, f.stall_s, f.stall_at_s, f.disconnect_after_s, f.seed) == (
        0.01, 0.5, 2.0, 5.0, 30.0, 7)
    for bad in ("drop=2", "explode=1", "stall=x", "drop", "refuse-pwm=0", "refuse-pwm=x"):
        with pytest.raises(ValueError):
            parse_fault(bad)
    assert parse_fault("refuse-pwm=3").refuse_pwm == 3


def test_constructor_rejects_what_a_nano_cannot_do():
    with pytest.raises(ValueError, match="baud"):
        VirtualNano(baud=12345)
    with pytest.raises(ValueError, match="listen"):
        VirtualNano(listen="udp://x")
