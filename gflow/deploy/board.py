"""The host's side of a deployed image's wire: identify, start, tune, watch and stop a model
running on the board (the frames are in firmware/README.md, "The deployed image").

    with DeployedBoard.open("/dev/ttyUSB0") as board:     # or socket://..., a pty
        board.identify()                                   # "Arduino Nano 328 (gflow deployed 1 02d76685)"
        board.start(decimation=1, silence_ms=500, on_silent="stop")
        rows = board.rows()                                # [(tick, (v0, v1, ...)), ...] since the last call
        board.set_params({3: 8.0})
        board.stop()                                       # every output 0

Every way out of the context (an exception, Ctrl-C, the end) sends stop: the board's outputs go
to 0. A reader thread splits what arrives into answers (by packet number) and stream rows
(packet 0).
"""

from __future__ import annotations

import queue
import re
import struct
import threading
import time
from dataclasses import dataclass

BAUD = 500_000
SOF, MAX_FRAME = 0xFF, 64
STREAM_PACKET = 0
CMD_SYNC, CMD_DEVICE_NAME, CMD_DISCONNECT = 0x0000, 0x0024, 0x0011
CMD_MODEL_INFO, CMD_START, CMD_STOP, CMD_SET_PARAMS = 0xFC10, 0xFC11, 0xFC12, 0xFC13
CMD_STATUS, CMD_GET_PARAMS, CMD_STALL = 0xFC14, 0xFC15, 0xFC1F
ON_SILENT = {"keep": 0, "stop": 1}
STATES = {0: "idle", 1: "running", 2: "stopped by the host", 3: "stopped: the host fell silent"}
STATUS_TEXT = {1: "not supported", 3: "bad arguments", 0x40: "already running",
               0x41: "a PWM pin the deployed image refuses (D3 and D11 are Timer2's, the tick's)",
               0x42: "a rate Timer2 cannot make exactly"}
NAME = re.compile(r"Arduino Nano 328 \(gflow deployed (?P<version>\d+) (?P<id>[0-9a-f]{8})\)")
PARAMS_PER_FRAME = (MAX_FRAME - 7) // 5


class BoardError(RuntimeError):
    """The board did not answer, answered an error, or is not a deployed image."""


@dataclass(frozen=True)
class ModelInfo:
    rate_hz: int
    n_adc: int
    n_pwm: int
    n_param: int
    n_log: int
    model_id: str
    adc_channels: tuple[int, ...]
    pwm_pins: tuple[int, ...]


@dataclass(frozen=True)
class BoardStatus:
    state: str
    reset_flags: int      # MCUSR at boot: 1 power-on, 2 external, 4 brown-out, 8 watchdog
    ticks: int
    overruns: int
    max_tick_cycles: int  # from the tick's due time, 64-cycle resolution at 1 kHz
    last_tick_cycles: int
    rows_dropped: int
    adc_late: int
    decimation: int

    @property
    def watchdog_reset(self) -> bool:
        return bool(self.reset_flags & 8)


def frame(packet: int, command: int, args: bytes = b"") -> bytes:
    body = bytes((SOF, 7 + len(args), packet >> 8, packet & 0xFF, command >> 8, command & 0xFF)) + args
    return body + bytes((sum(body) & 0xFF,))


class DeployedBoard:
    """A session with a board running gflow's deployed image (over any pyserial port)."""

    def __init__(self, port, *, timeout_s: float = 0.5, retries: int = 2):
        self.port = port
        self.timeout_s, self.retries = timeout_s, retries
        self.packet = 0
        self.answers: queue.Queue[tuple[int, int, bytes]] = queue.Queue()
        self._rows: list[tuple[int, tuple[float, ...]]] = []
        self._rows_lock = threading.Lock()
        self.bad_frames = 0
        self.n_log: int | None = None
        self.last_tick = -1
        self.answer_tick = -1
        self._closing = threading.Event()
        self._reader = threading.Thread(target=self._read, name="deployed-board", daemon=True)
        self._reader.start()

    @classmethod
    def open(cls, url: str, *, baud: int = BAUD, boot_wait_s: float = 0.0, timeout_s: float = 0.5,
             retries: int = 2) -> "DeployedBoard":
        """Open the port (a path or a pyserial URL), wait for the board to boot, sync."""
        import serial
        try:
            port = serial.serial_for_url(url, baudrate=baud, timeout=0.02)
        except (serial.SerialException, ValueError, OSError) as e:
            raise BoardError(f"cannot open {url}: {e}") from None
        if boot_wait_s:
            time.sleep(boot_wait_s)       # opening a Nano's port resets it (DTR)
            port.reset_input_buffer()
        board = cls(port, timeout_s=timeout_s, retries=retries)
        try:
            board.request(CMD_SYNC)
        except BaseException:
            board.close(stop=False)
            raise
        return board

    # --- the reader -----------------------------------------------------------------------------
    def _read(self) -> None:
        buf = bytearray()
        while not self._closing.is_set():
            try:
                chunk = self.port.read(4096)
            except (OSError, ValueError, TypeError, AttributeError):   # closed under us, or the device went away
                if self._closing.is_set():
                    return
                time.sleep(0.01)
                continue
            if not chunk:
                continue
            buf += chunk
            self._split(buf)

    def _split(self, buf: bytearray) -> None:
        while True:
            start = buf.find(SOF)
            if start < 0:
                buf.clear()
                return
            del buf[:start]
            if len(buf) < 2:
                return
            size = buf[1]
            if not 6 <= size <= MAX_FRAME:
                self.bad_frames += 1
                del buf[0]
                continue
            if len(buf) < size:
                return
            f = bytes(buf[:size])
            if sum(f[:-1]) & 0xFF != f[-1]:
                self.bad_frames += 1
                del buf[0]
                continue
            del buf[:size]
            packet, status, data = f[2] << 8 | f[3], f[4], f[5:-1]
            if packet == STREAM_PACKET:
                self._row(data)
            else:
                self.answer_tick = self.last_tick   # the last row before this answer: a write's tick (the panel's log)
                self.answers.put((packet, status, data))

    def _row(self, data: bytes) -> None:
        n = (len(data) - 4) // 4
        if len(data) != 4 + 4 * n or (self.n_log is not None and n != self.n_log):
            self.bad_frames += 1
            return
        tick = int.from_bytes(data[:4], "little")
        if tick <= self.last_tick:          # rows come in tick order: a corrupt frame that passed the checksum
            self.bad_frames += 1
            return
        values = struct.unpack(f"<{n}f", data[4:])
        with self._rows_lock:
            self._rows.append((tick, values))
            self.last_tick = tick

    def rows(self) -> list[tuple[int, tuple[float, ...]]]:
        """The stream rows received since the last call: (tick, logged values)."""
        with self._rows_lock:
            out, self._rows = self._rows, []
        return out

    # --- requests --------------------------------------------------------------------------------
    def request(self, command: int, args: bytes = b"", *, ok: tuple[int, ...] = (0,)) -> bytes:
        """Send a command and wait for its answer; its data. BoardError on silence or an error status."""
        for _ in range(self.retries + 1):
            self.packet = self.packet % 0xFFFF + 1          # 1..65535: packet 0 is the stream's
            sent = self.packet
            self.port.write(frame(sent, command, args))
            deadline = time.monotonic() + self.timeout_s
            while (left := deadline - time.monotonic()) > 0:
                try:
                    packet, status, data = self.answers.get(timeout=left)
                except queue.Empty:
                    break
                if packet != sent:
                    continue                                 # a late answer to an earlier try
                if status not in ok:
                    raise BoardError(f"command 0x{command:04X} answered status {status}"
                                     + (f" ({STATUS_TEXT[status]})" if status in STATUS_TEXT else ""))
                return data
        raise BoardError(f"no answer to command 0x{command:04X} within {self.timeout_s:g} s "
                         f"({self.retries + 1} tries)")

    def identify(self) -> tuple[str, str]:
        """(device name, model id); BoardError when the board is not running a deployed image."""
        name = self.request(CMD_DEVICE_NAME).rstrip(b"\0").decode("ascii", "replace")
        m = NAME.fullmatch(name)
        if not m:
            raise BoardError(f"the board calls itself '{name}', not a gflow deployed image")
        return name, m["id"]

    def model_info(self) -> ModelInfo:
        d = self.request(CMD_MODEL_INFO)
        rate, n_adc, n_pwm, n_param, n_log, model_id = struct.unpack("<IBBBBI", d[:12])
        self.n_log = n_log
        return ModelInfo(rate, n_adc, n_pwm, n_param, n_log, f"{model_id:08x}",
                         tuple(d[12:12 + n_adc]), tuple(d[12 + n_adc:12 + n_adc + n_pwm]))

    def start(self, *, decimation: int = 1, silence_ms: int = 0, on_silent: str = "keep") -> None:
        """Reset the model (keeping its parameters) and run it; a row every `decimation` ticks.
        silence_ms > 0 with on_silent 'stop': the board stops itself (outputs 0) when no frame
        has come from the host for that long."""
        if self.n_log is None:
            self.model_info()
        self.rows()
        self.last_tick = -1
        self.request(CMD_START, struct.pack("<HHB", decimation, silence_ms, ON_SILENT[on_silent]))

    def stop(self) -> int:
        """Stop the loop, every output 0; the ticks it ran."""
        return int.from_bytes(self.request(CMD_STOP), "little")

    def set_params(self, values: dict[int, float]) -> None:
        """Write parameter slots; each frame's slots change together, between two ticks."""
        items = sorted(values.items())
        for i in range(0, len(items), PARAMS_PER_FRAME):
            chunk = items[i:i + PARAMS_PER_FRAME]
            self.request(CMD_SET_PARAMS, b"".join(struct.pack("<Bf", s, v) for s, v in chunk))

    def get_params(self, first: int, count: int) -> tuple[float, ...]:
        return struct.unpack(f"<{count}f", self.request(CMD_GET_PARAMS, bytes((first, count))))

    def status(self) -> BoardStatus:
        d = self.request(CMD_STATUS)
        state, flags, ticks, *rest = struct.unpack("<BBIHHHHHH", d)
        return BoardStatus(STATES.get(state, f"state {state}"), flags, ticks, *rest)

    def stall(self) -> None:
        """Hang the board's main loop (the watchdog's test): it resets within 120 ms."""
        self.request(CMD_STALL)

    def close(self, *, stop: bool = True) -> None:
        """Stop the loop (outputs 0) unless stop=False, then close the port."""
        try:
            if stop:
                try:
                    self.stop()
                except (BoardError, OSError):
                    pass
        finally:
            self._closing.set()
            try:
                self.port.close()
            except OSError:
                pass            # the device is gone already
            self._reader.join(1.0)

    def __enter__(self) -> "DeployedBoard":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
