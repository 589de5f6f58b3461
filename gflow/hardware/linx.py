"""The LINX serial protocol as pure functions: frame building, parsing, resynchronisation and the per-command payload encodings."""

from __future__ import annotations

import re
from typing import Iterable, NamedTuple, Sequence

from gflow.errors import LinxProtocolError
from gflow.hardware.linx_protocol import (  # noqa: F401 - re-exported: callers write linx.CMD_SYNC
    SOF, MAX_FRAME, MIN_COMMAND_SIZE, MIN_RESPONSE_SIZE, MAX_COMMAND_ARGS, MAX_RESPONSE_DATA,
    BITS_PER_BYTE_8N1, PARTIAL_FRAME_TIMEOUT_S, SET_BAUD_DELAY_S, DEFAULT_BAUD, CMD_SYNC, CMD_GET_DEVICE_ID,
    CMD_GET_API_VERSION, CMD_GET_MAX_BAUD, CMD_SET_BAUD, CMD_GET_DIO_CHANNELS, CMD_GET_AI_CHANNELS,
    CMD_GET_AO_CHANNELS, CMD_GET_PWM_CHANNELS, CMD_GET_QE_CHANNELS, CMD_GET_UART_CHANNELS,
    CMD_GET_I2C_CHANNELS, CMD_GET_SPI_CHANNELS, CMD_GET_CAN_CHANNELS, CMD_DISCONNECT, CMD_GET_DEVICE_NAME,
    CMD_DIGITAL_WRITE, CMD_DIGITAL_READ, CMD_GET_AI_REFERENCE, CMD_ANALOG_READ, CMD_ANALOG_WRITE,
    CMD_PWM_OPEN, CMD_PWM_SET_MODE, CMD_PWM_SET_FREQUENCY, CMD_PWM_SET_DUTY, CMD_CUSTOM_FIRST,
    CMD_GFLOW_EXCHANGE, STOCK_NANO_NAME, GFLOW_FIRMWARE_VERSION, GFLOW_NANO_NAME, CHANNEL_LIST_COMMANDS,
    COMMAND_NAMES, STATUS_OK, STATUS_NOT_SUPPORTED, STATUS_RESEND, STATUS_UNKNOWN_ERROR,
    STATUS_DIGITAL_PIN_MISSING, STATUS_AI_REF_MODE_ERROR, STATUS_AI_REF_VALUE_ERROR, STATUS_NAMES,
    AI_RESOLUTION_BITS, E_BAD_START, E_BAD_SIZE, E_OVERSIZE, E_CHECKSUM, E_PACKET, E_PAYLOAD,
)

_GFLOW_NAME = re.compile(r"\(gflow (\d+)\)")


def gflow_firmware_version(name: str) -> int | None:
    """The version of gflow's firmware a device name announces ('... (gflow 1)' -> 1), or None
    for any other firmware (stock LINX among them)."""
    m = _GFLOW_NAME.search(name)
    return int(m.group(1)) if m else None


class Command(NamedTuple):
    """A host -> device frame: packet number, command number, argument bytes."""

    packet: int
    cmd: int
    args: bytes


class Response(NamedTuple):
    """A device -> host frame: echoed packet number, status byte, data bytes."""

    packet: int
    status: int
    data: bytes


def command_name(cmd: int) -> str:
    """'analog read (0x0064)': the name and number of a command, for messages."""
    name = COMMAND_NAMES.get(cmd, "custom command" if cmd >= CMD_CUSTOM_FIRST else "command")
    return f"{name} (0x{cmd:04X})"


def status_name(status: int) -> str:
    return f"{status} ({STATUS_NAMES.get(status, 'peripheral error' if status >= 128 else 'unknown status')})"


def hexdump(data: bytes | bytearray, limit: int = MAX_FRAME) -> str:
    text = bytes(data[:limit]).hex(" ").upper()
    return text + (" ..." if len(data) > limit else "")


def checksum(data: bytes | bytearray) -> int:
    """Sum of the bytes, mod 256: the last byte of every frame is this over all before it."""
    return sum(data) & 0xFF


# --- whole frames -----------------------------------------------------------------------------
def build_command(packet: int, cmd: int, args: bytes | bytearray | Sequence[int] = b"") -> bytes:
    """One command frame: FF, size, packet (u16 BE), command (u16 BE), args, checksum."""
    if not 0 <= packet <= 0xFFFF:
        raise ValueError(f"LINX packet number must be 0..65535, got {packet}")
    if not 0 <= cmd <= 0xFFFF:
        raise ValueError(f"LINX command number must be 0..0xFFFF, got {cmd}")
    args = bytes(args)
    size = MIN_COMMAND_SIZE + len(args)
    if size > MAX_FRAME:
        raise ValueError(f"{command_name(cmd)} frame would be {size} bytes; the Nano accepts at most "
                         f"{MAX_FRAME} ({MAX_COMMAND_ARGS} argument bytes), got {len(args)}")
    frame = bytearray((SOF, size, packet >> 8, packet & 0xFF, cmd >> 8, cmd & 0xFF))
    frame += args
    frame.append(checksum(frame))
    return bytes(frame)


def build_response(packet: int, status: int = STATUS_OK, data: bytes | bytearray | Sequence[int] = b"") -> bytes:
    """One response frame: FF, size, echoed packet, status, data, checksum."""
    data = bytes(data)
    size = MIN_RESPONSE_SIZE + len(data)
    if size > MAX_FRAME:
        raise ValueError(f"response frame would be {size} bytes; at most {MAX_FRAME} allowed")
    if not 0 <= status <= 0xFF:
        raise ValueError(f"LINX status must be one byte, got {status}")
    frame = bytearray((SOF, size, (packet >> 8) & 0xFF, packet & 0xFF, status))
    frame += data
    frame.append(checksum(frame))
    return bytes(frame)


def _check_frame(buf: bytes, min_size: int, what: str, device: str | None) -> None:
    if not buf:
        raise LinxProtocolError(f"empty {what}", device=device, code=E_BAD_SIZE)
    if buf[0] != SOF:
        raise LinxProtocolError(f"{what} starts with 0x{buf[0]:02X}, expected 0x{SOF:02X}: {hexdump(buf)}",
                                device=device, code=E_BAD_START)
    if len(buf) > MAX_FRAME:
        raise LinxProtocolError(f"oversize {what}: {len(buf)} bytes, at most {MAX_FRAME}: {hexdump(buf)}",
                                device=device, code=E_OVERSIZE)
    if len(buf) < min_size:
        raise LinxProtocolError(f"{what} too short: {len(buf)} bytes, at least {min_size}: {hexdump(buf)}",
                                device=device, code=E_BAD_SIZE)
    if buf[1] != len(buf):
        raise LinxProtocolError(f"wrong size: {what} size byte says {buf[1]}, frame has {len(buf)} bytes: "
                                f"{hexdump(buf)}", device=device, code=E_BAD_SIZE)
    expected = checksum(buf[:-1])
    if buf[-1] != expected:
        raise LinxProtocolError(f"bad checksum in {what}: expected 0x{expected:02X}, got 0x{buf[-1]:02X}: "
                                f"{hexdump(buf)}", device=device, code=E_CHECKSUM)


def check_packet(packet: int, expect_packet: int, *, device: str | None = None, what: str = "response") -> None:
    if packet != expect_packet:
        raise LinxProtocolError(f"packet mismatch: {what} echoes packet {packet}, expected {expect_packet}",
                                device=device, code=E_PACKET)


def parse_response(buf: bytes | bytearray, expect_packet: int | None = None, *,
                   device: str | None = None) -> Response:
    """Exactly one response frame -> Response; any flaw raises LinxProtocolError saying which."""
    buf = bytes(buf)
    _check_frame(buf, MIN_RESPONSE_SIZE, "response", device)
    resp = Response((buf[2] << 8) | buf[3], buf[4], buf[5:-1])
    if expect_packet is not None:
        check_packet(resp.packet, expect_packet, device=device)
    return resp


def parse_command(buf: bytes | bytearray, *, device: str | None = None) -> Command:
    """Exactly one command frame -> Command (what a board does with what it received)."""
    buf = bytes(buf)
    _check_frame(buf, MIN_COMMAND_SIZE, "command", device)
    return Command((buf[2] << 8) | buf[3], (buf[4] << 8) | buf[5], buf[6:-1])


class FrameReader:
    """Incremental, resynchronising frame parser for a byte stream.

    feed() bytes as they come; next_frame() returns the next valid frame or None when more
    bytes are needed. Bytes before a start byte are skipped; a candidate frame with a size
    below the minimum, above MAX_FRAME or a bad checksum is rejected, and the search resumes
    one byte after its start byte, so a real frame hidden behind a false start is still found.
    Every rejection is counted and the last one kept (last_error) for the caller's message.
    """

    def __init__(self, kind: str = "response", *, device: str | None = None):
        if kind not in ("response", "command"):
            raise ValueError(f"FrameReader kind must be 'response' or 'command', got {kind!r}")
        self.kind = kind
        self.device = device
        self._min = MIN_RESPONSE_SIZE if kind == "response" else MIN_COMMAND_SIZE
        self._buf = bytearray()
        self.skipped = 0          # garbage bytes dropped before a start byte
        self.rejected = 0         # candidate frames rejected (size, oversize, checksum, packet)
        self.last_error: LinxProtocolError | None = None

    def feed(self, data: bytes | bytearray) -> None:
        self._buf += data

    def clear(self) -> None:
        self._buf.clear()

    @property
    def buffered(self) -> int:
        return len(self._buf)

    def missing(self) -> int:
        """Bytes still to come of a frame whose start has arrived (0 when none is begun).

        Call after next_frame() returned None: the buffer then holds nothing, a lone start
        byte, or the start of one plausible frame."""
        buf = self._buf
        if not buf or buf[0] != SOF:
            return 0
        if len(buf) < 2:
            return self._min - 1
        return max(0, buf[1] - len(buf))

    def bytes_needed(self) -> int:
        """How many more bytes complete the frame being assembled (at least 1)."""
        buf = self._buf
        start = buf.find(SOF)
        if start < 0:
            return 2
        have = len(buf) - start
        if have < 2:
            return 2 - have
        size = buf[start + 1]
        if size < self._min or size > MAX_FRAME:
            return 1
        return max(1, size - have)

    def _reject(self, code: str, message: str) -> None:
        self.rejected += 1
        self.last_error = LinxProtocolError(message, device=self.device, code=code)
        del self._buf[0]            # drop the false start byte, resynchronise on the next 0xFF

    def next_frame(self, expect_packet: int | None = None) -> Response | Command | None:
        buf = self._buf
        while True:
            start = buf.find(SOF)
            if start < 0:
                self.skipped += len(buf)
                buf.clear()
                return None
            if start:
                self.skipped += start
                del buf[:start]
            if len(buf) < 2:
                return None
            size = buf[1]
            if size > MAX_FRAME:
                self._reject(E_OVERSIZE, f"oversize {self.kind}: size byte {size} > {MAX_FRAME}")
                continue
            if size < self._min:
                self._reject(E_BAD_SIZE, f"wrong size: {self.kind} size byte {size} below the minimum {self._min}")
                continue
            if len(buf) < size:
                return None
            frame = bytes(buf[:size])
            expected = checksum(frame[:-1])
            if frame[-1] != expected:
                self._reject(E_CHECKSUM, f"bad checksum in {self.kind}: expected 0x{expected:02X}, "
                                         f"got 0x{frame[-1]:02X}: {hexdump(frame)}")
                continue
            del buf[:size]
            packet = (frame[2] << 8) | frame[3]
            if expect_packet is not None and packet != expect_packet:
                self.rejected += 1
                self.last_error = LinxProtocolError(
                    f"packet mismatch: {self.kind} echoes packet {packet}, expected {expect_packet}",
                    device=self.device, code=E_PACKET)
                continue
            if self.kind == "response":
                return Response(packet, frame[4], frame[5:-1])
            return Command(packet, (frame[4] << 8) | frame[5], frame[6:-1])


# --- payload encodings ------------------------------------------------------------------------
def encode_u32(value: int) -> bytes:
    if not 0 <= value <= 0xFFFFFFFF:
        raise ValueError(f"u32 out of range: {value}")
    return value.to_bytes(4, "big")


def decode_u32(data: bytes, *, what: str = "u32", device: str | None = None) -> int:
    expect_length(data, 4, what, device=device)
    return int.from_bytes(data, "big")


def expect_length(data: bytes, n: int, what: str, *, device: str | None = None) -> None:
    if len(data) != n:
        raise LinxProtocolError(f"{what}: expected {n} data byte{'s' if n != 1 else ''}, got {len(data)}: "
                                f"{hexdump(data)}", device=device, code=E_PAYLOAD)


def _check_bytes(values: Iterable[int], what: str) -> bytes:
    values = list(values)
    for v in values:
        if not isinstance(v, int) or not 0 <= v <= 255:
            raise ValueError(f"{what} must be integers 0..255, got {v!r}")
    return bytes(values)


def pack_bits_lsb_first(bits: Sequence[int]) -> bytes:
    """Digital write's order: value i is bit (i % 8) of byte i // 8."""
    out = bytearray((len(bits) + 7) // 8)
    for i, b in enumerate(bits):
        if b:
            out[i >> 3] |= 1 << (i & 7)
    return bytes(out)


def unpack_bits_lsb_first(data: bytes, n: int) -> list[int]:
    return [(data[i >> 3] >> (i & 7)) & 1 for i in range(n)]


def pack_bits_msb_first(bits: Sequence[int]) -> bytes:
    """Digital read's order: value i is bit 7 - (i % 8) of byte i // 8."""
    out = bytearray((len(bits) + 7) // 8)
    for i, b in enumerate(bits):
        if b:
            out[i >> 3] |= 0x80 >> (i & 7)
    return bytes(out)


def unpack_bits_msb_first(data: bytes, n: int) -> list[int]:
    return [(data[i >> 3] >> (7 - (i & 7))) & 1 for i in range(n)]


def pack_bit_stream(values: Sequence[int], bits: int = AI_RESOLUTION_BITS) -> bytes:
    """Values as one little-endian bit stream, `bits` each: value 0 in bits 0..bits-1, ..."""
    acc = 0
    limit = 1 << bits
    for i, v in enumerate(values):
        if not 0 <= v < limit:
            raise ValueError(f"value {i} = {v} does not fit in {bits} bits")
        acc |= v << (i * bits)
    return acc.to_bytes((len(values) * bits + 7) // 8, "little")


def unpack_bit_stream(data: bytes, n: int, bits: int = AI_RESOLUTION_BITS) -> list[int]:
    acc = int.from_bytes(data, "little")
    mask = (1 << bits) - 1
    return [(acc >> (i * bits)) & mask for i in range(n)]


def analog_data_length(n: int, bits: int = AI_RESOLUTION_BITS) -> int:
    """Data bytes of an analog read response for n channels: resolution byte + packed values."""
    return 1 + (n * bits + 7) // 8


def encode_digital_write(pins: Sequence[int], values: Sequence[int]) -> bytes:
    if len(pins) != len(values):
        raise ValueError(f"digital write: {len(pins)} pins but {len(values)} values")
    for v in values:
        if v not in (0, 1, True, False):
            raise ValueError(f"digital write values must be 0 or 1, got {v!r}")
    return bytes((len(pins),)) + _check_bytes(pins, "digital pins") + pack_bits_lsb_first(values)


def decode_digital_write(args: bytes) -> tuple[list[int], list[int]]:
    """Board side: args -> (pins, values); raises ValueError if the lengths disagree."""
    if not args:
        raise ValueError("digital write without a pin count")
    n = args[0]
    if len(args) != 1 + n + (n + 7) // 8:
        raise ValueError(f"digital write of {n} pins needs {1 + n + (n + 7) // 8} argument bytes, got {len(args)}")
    return list(args[1:1 + n]), unpack_bits_lsb_first(args[1 + n:], n)


def encode_digital_read(pins: Sequence[int]) -> bytes:
    return _check_bytes(pins, "digital pins")


def decode_digital_read(data: bytes, n: int, *, device: str | None = None) -> list[int]:
    expect_length(data, (n + 7) // 8, f"digital read of {n} pins", device=device)
    return unpack_bits_msb_first(data, n)


def encode_analog_read(channels: Sequence[int]) -> bytes:
    return _check_bytes(channels, "analog channels")


def encode_analog_values(counts: Sequence[int], bits: int = AI_RESOLUTION_BITS) -> bytes:
    """Board side: the data of an analog read response (resolution byte, packed values)."""
    return bytes((bits,)) + pack_bit_stream(counts, bits)


def decode_analog_read(data: bytes, n: int, *, device: str | None = None,
                       what: str = "analog read") -> list[int]:
    """Response data of an analog read (or the gflow exchange) of n channels -> counts."""
    if not data:
        raise LinxProtocolError(f"{what} of {n} channels: no resolution byte", device=device, code=E_PAYLOAD)
    bits = data[0]
    if not 1 <= bits <= 16:
        raise LinxProtocolError(f"{what}: resolution byte {bits} is not a plausible ADC resolution",
                                device=device, code=E_PAYLOAD)
    expect_length(data, analog_data_length(n, bits), f"{what} of {n} channels at {bits} bits", device=device)
    return unpack_bit_stream(data[1:], n, bits)


def encode_pwm_duty(pins: Sequence[int], duties: Sequence[int]) -> bytes:
    if len(pins) != len(duties):
        raise ValueError(f"PWM set: {len(pins)} pins but {len(duties)} duties")
    return bytes((len(pins),)) + _check_bytes(pins, "PWM pins") + _check_bytes(duties, "PWM duties")


def decode_pwm_duty(args: bytes) -> tuple[list[int], list[int]]:
    if not args:
        raise ValueError("PWM set without a pin count")
    n = args[0]
    if len(args) != 1 + 2 * n:
        raise ValueError(f"PWM set of {n} pins needs {1 + 2 * n} argument bytes, got {len(args)}")
    return list(args[1:1 + n]), list(args[1 + n:])


def encode_exchange(ai_channels: Sequence[int], pwm_pins: Sequence[int], duties: Sequence[int]) -> bytes:
    """gflow's 0xFC00 arguments: n_ai, channels[n_ai], n_pwm, pins[n_pwm], duties[n_pwm]."""
    if len(pwm_pins) != len(duties):
        raise ValueError(f"exchange: {len(pwm_pins)} PWM pins but {len(duties)} duties")
    return (bytes((len(ai_channels),)) + _check_bytes(ai_channels, "analog channels")
            + bytes((len(pwm_pins),)) + _check_bytes(pwm_pins, "PWM pins") + _check_bytes(duties, "PWM duties"))


def decode_exchange(args: bytes) -> tuple[list[int], list[int], list[int]]:
    """Board side: 0xFC00 arguments -> (ai channels, pwm pins, duties); ValueError if malformed."""
    if not args:
        raise ValueError("exchange without an analog channel count")
    n_ai = args[0]
    if len(args) < 2 + n_ai:
        raise ValueError(f"exchange: {n_ai} analog channels need at least {2 + n_ai} argument bytes, got {len(args)}")
    n_pwm = args[1 + n_ai]
    if len(args) != 2 + n_ai + 2 * n_pwm:
        raise ValueError(f"exchange of {n_ai} analog channels and {n_pwm} PWM pins needs "
                         f"{2 + n_ai + 2 * n_pwm} argument bytes, got {len(args)}")
    pins_at = 2 + n_ai
    return list(args[1:1 + n_ai]), list(args[pins_at:pins_at + n_pwm]), list(args[pins_at + n_pwm:])


def decode_device_id(data: bytes, *, device: str | None = None) -> tuple[int, int]:
    expect_length(data, 2, "get device id", device=device)
    return data[0], data[1]


def decode_api_version(data: bytes, *, device: str | None = None) -> tuple[int, int, int]:
    expect_length(data, 3, "get API version", device=device)
    return data[0], data[1], data[2]


def decode_device_name(data: bytes) -> str:
    """Device name bytes (with the firmware's trailing NUL) -> text."""
    return data.split(b"\0", 1)[0].decode("latin-1")


def wire_time_s(n_bytes: int, baud: int, bits_per_byte: int = BITS_PER_BYTE_8N1) -> float:
    """Seconds n_bytes occupy a UART line at baud (8N1: 10 bits a byte)."""
    return n_bytes * bits_per_byte / baud
