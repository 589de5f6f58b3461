"""The virtual Nano: a LINX-speaking Arduino Nano in software, with wire timing, a plant behind its pins and faults on demand."""

from __future__ import annotations

import os
import random
import select
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Callable

from gflow.hardware import linx
from gflow.hardware.endpoints import PtyEndpoint, TcpEndpoint
from gflow.hardware.plants import BeamPlant, Plant

# What a Nano 328 with LINX firmware reports (shared/LINX.md, LinxArduinoNano328.cpp).
DEVICE_FAMILY = 0x02
DEVICE_ID = 0x05
API_VERSION = (3, 0, 0)
DEVICE_NAME = b"Arduino Nano 328\0"
AI_REFERENCE_UV = 5_000_000
MAX_BAUD = 115200
SUPPORTED_BAUDS = (300, 600, 1200, 2400, 4800, 9600, 14400, 19200, 28800, 31250, 38400, 57600, 115200)
CHANNELS = {
    "dio": tuple(range(14)), "ai": tuple(range(8)), "ao": (), "pwm": (3, 5, 6, 9, 10, 11),
    "qe": (), "uart": (0,), "i2c": (0,), "spi": (0,), "can": (),
}
ADC_CONVERSION_S = 104e-6       # one 10-bit conversion at the Arduino core's ADC clock
IDLE_POLL_S = 0.05              # longest the board thread sleeps without looking at stop()
SPIN_S = 200e-6                 # an answer due sooner than this is waited for by spinning
HISTORY_LIMIT = 100_000
MAX_AI_PER_FRAME = 45           # the most 10-bit values an answer of at most 64 bytes holds

# Commands whose answer is always the same: status 0 and these data bytes.
FIXED_ANSWERS = {
    linx.CMD_SYNC: b"",
    linx.CMD_GET_DEVICE_ID: bytes((DEVICE_FAMILY, DEVICE_ID)),
    linx.CMD_GET_API_VERSION: bytes(API_VERSION),
    linx.CMD_GET_MAX_BAUD: linx.encode_u32(MAX_BAUD),
    linx.CMD_DISCONNECT: b"",
    linx.CMD_GET_DEVICE_NAME: DEVICE_NAME,
    linx.CMD_GET_AI_REFERENCE: linx.encode_u32(AI_REFERENCE_UV),
    **{cmd: bytes(CHANNELS[kind]) for kind, cmd in linx.CHANNEL_LIST_COMMANDS.items()},
}


@dataclass
class Faults:
    """Faults a virtual board injects: per-byte drop/corrupt probabilities (both directions),
    a stall of stall_s seconds starting stall_at_s after start, an unplug after disconnect_after_s."""

    drop_rate: float = 0.0
    corrupt_rate: float = 0.0
    stall_at_s: float | None = None
    stall_s: float = 0.0
    disconnect_after_s: float | None = None
    seed: int | None = 0


def parse_fault(text: str, faults: Faults | None = None) -> Faults:
    """'drop=0.01', 'corrupt=0.001', 'stall=2@5' (2 s from t=5 s), 'disconnect=30', 'seed=7'."""
    faults = faults or Faults()
    kind, sep, value = text.partition("=")
    kinds = ("drop", "corrupt", "stall", "disconnect", "seed")
    if not sep or kind not in kinds:
        raise ValueError(f"'{text}': expected one of {', '.join(k + '=...' for k in kinds)}")
    try:
        if kind in ("drop", "corrupt"):
            rate = float(value)
            if not 0.0 <= rate <= 1.0:
                raise ValueError
            setattr(faults, f"{kind}_rate", rate)
        elif kind == "stall":
            length, _, start = value.partition("@")
            faults.stall_s, faults.stall_at_s = float(length), float(start or 0.0)
        elif kind == "disconnect":
            faults.disconnect_after_s = float(value)
        else:
            faults.seed = int(value)
    except ValueError:
        hint = {"drop": "a probability 0..1", "corrupt": "a probability 0..1", "stall": "SECONDS[@START_S]",
                "disconnect": "seconds after start", "seed": "an integer"}[kind]
        raise ValueError(f"'{text}': {kind} takes {hint}") from None
    return faults


def _reduce_timer_slack() -> None:
    """Ask Linux to wake this thread within ~1 us of its deadlines (default slack is 50 us)."""
    if sys.platform.startswith("linux"):
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(29, 1000, 0, 0, 0)   # PR_SET_TIMERSLACK, nanoseconds; failure is harmless


class VirtualNano:
    """A LINX Nano answering on a pty or TCP port from a background thread.

    Wire timing: a byte reaches the board latency_ms after the host wrote it plus 10/baud per
    byte (the line is serial), an answer leaves after processing (ADC conversions, the 1 s of
    set-baud) and reaches the host its wire time plus latency_ms later. The plant is advanced
    by the wall-clock time between requests. Records pwm_history [(t, {pin: duty})],
    last_pwm, digital_history, frames [(t, Command)] and counters in stats.
    """

    def __init__(self, listen: str = "pty", baud: int = linx.DEFAULT_BAUD, latency_ms: float = 1.0,
                 plant: Plant | None = None, *, custom_command: bool = True, faults: Faults | None = None,
                 adc_conversion_s: float = ADC_CONVERSION_S, clock: Callable[[], float] = time.monotonic):
        if baud not in SUPPORTED_BAUDS:
            raise ValueError(f"virtual Nano baud {baud} is not one the Nano supports: {SUPPORTED_BAUDS}")
        if listen != "pty" and not listen.startswith("tcp://"):
            raise ValueError(f"listen must be 'pty' or 'tcp://HOST:PORT', got {listen!r}")
        self.listen = listen
        self.initial_baud = self.baud = baud
        self.latency_s = latency_ms / 1000.0
        self.plant = plant if plant is not None else BeamPlant()
        self.custom_command = custom_command
        self.faults = faults or Faults()
        self.adc_conversion_s = adc_conversion_s
        self.clock = clock
        self._rng = random.Random(self.faults.seed)
        self._lock = threading.Lock()
        self._drop_next = {"rx": 0, "tx": 0}
        self._corrupt_next = {"rx": 0, "tx": 0}
        self._misnumber_next = 0
        self._stall_until = -1.0
        self._unplug_at: float | None = None
        self.pwm_history: list[tuple[float, dict[int, int]]] = []
        self.digital_history: list[tuple[float, dict[int, int]]] = []
        self.frames: deque[tuple[float, linx.Command]] = deque(maxlen=HISTORY_LIMIT)
        self.last_pwm: dict[int, int] = {pin: 0 for pin in CHANNELS["pwm"]}
        self.digital_out: dict[int, int] = {}
        self.stats = dict(frames=0, bad_start=0, bad_size=0, bad_checksum=0, partial_timeouts=0,
                          unsupported=0, dropped=0, corrupted=0, stalled_bytes=0, connections=0)
        self.unplugged = threading.Event()
        self.error: BaseException | None = None
        self._endpoint = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._handlers = {
            linx.CMD_SET_BAUD: self._set_baud, linx.CMD_DIGITAL_WRITE: self._digital_write,
            linx.CMD_DIGITAL_READ: self._digital_read, linx.CMD_ANALOG_READ: self._analog_read,
            linx.CMD_PWM_SET_DUTY: self._pwm_set,
        }
        if custom_command:
            self._handlers[linx.CMD_GFLOW_EXCHANGE] = self._exchange

    # --- lifecycle ------------------------------------------------------------------------------
    def start(self) -> "VirtualNano":
        if self.listen == "pty":
            self._endpoint = PtyEndpoint()
        else:
            host, _, port = self.listen[len("tcp://"):].rpartition(":")
            self._endpoint = TcpEndpoint(host or "127.0.0.1", int(port or 0))
        self._wake_r, self._wake_w = os.pipe()
        self.plant.reset()
        self.t0 = self.clock()
        self._reset_link(self.t0)
        self._plant_t = self.t0
        f = self.faults
        if f.stall_at_s is not None and f.stall_s > 0:
            self._stall_from, self._stall_until = self.t0 + f.stall_at_s, self.t0 + f.stall_at_s + f.stall_s
        else:
            self._stall_from = self.t0
        if f.disconnect_after_s is not None:
            self._unplug_at = self.t0 + f.disconnect_after_s
        self._thread = threading.Thread(target=self._run, name=f"virtual-nano {self.url}", daemon=True)
        self._thread.start()
        return self

    @property
    def url(self) -> str:
        if self._endpoint is None:
            raise RuntimeError("the virtual Nano has no port until start()")
        return self._endpoint.url

    def stop(self) -> None:
        if self._thread is None:
            return
        self._stop.set()
        os.write(self._wake_w, b"x")
        self._thread.join(timeout=2.0)
        self._thread = None
        if not self.unplugged.is_set():
            self._endpoint.close()
        os.close(self._wake_r)
        os.close(self._wake_w)
        if self.error is not None:
            raise RuntimeError(f"the virtual Nano on {self.url} failed") from self.error

    def __enter__(self) -> "VirtualNano":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # --- faults on demand -----------------------------------------------------------------------
    def drop_next(self, n: int = 1, direction: str = "rx") -> None:
        """Lose the next n bytes the board receives ('rx') or sends ('tx')."""
        with self._lock:
            self._drop_next[direction] += n

    def corrupt_next(self, n: int = 1, direction: str = "rx") -> None:
        """Flip bits in the next n bytes received ('rx') or sent ('tx')."""
        with self._lock:
            self._corrupt_next[direction] += n

    def misnumber_next(self, n: int = 1) -> None:
        """Echo a wrong packet number (top bit flipped) in the next n answers."""
        with self._lock:
            self._misnumber_next += n

    def stall(self, seconds: float) -> None:
        """Stop answering for `seconds`: what arrives meanwhile is lost."""
        now = self.clock()
        with self._lock:
            self._stall_from, self._stall_until = now, now + seconds

    def disconnect(self, after_s: float = 0.0) -> None:
        """Unplug: close the pty or socket after_s from now."""
        self._unplug_at = self.clock() + after_s
        os.write(self._wake_w, b"x")

    # --- timing model ---------------------------------------------------------------------------
    def _byte_time(self) -> float:
        return linx.BITS_PER_BYTE_8N1 / self.baud

    def _reset_link(self, now: float) -> None:
        """Power-on / DTR reset / listener restart: 9600 (the initial rate), empty buffers."""
        self.baud = self.initial_baud
        self._rx: deque[tuple[float, int]] = deque()
        self._tx: deque[tuple[float, bytes]] = deque()
        self._rx_free = self._tx_free = self._busy_until = now
        self._header: tuple[int, float] | None = None   # (size, deadline) of a frame being received

    def _power_on_reset(self, t: float) -> None:
        if t > self._plant_t:
            self.plant.advance(t - self._plant_t, self.last_pwm)
            self._plant_t = t
        self.last_pwm = {pin: 0 for pin in self.last_pwm}
        self.digital_out.clear()
        self._reset_link(t)

    def _fault(self, table: dict, direction: str, rate: float) -> bool:
        if table[direction] > 0:
            table[direction] -= 1
            return True
        return rate > 0 and self._rng.random() < rate

    def _ingest(self, data: bytes, t_seen: float) -> None:
        if self._stall_from <= t_seen < self._stall_until:
            self.stats["stalled_bytes"] += len(data)
            return
        bt = self._byte_time()
        arrival = max(t_seen + self.latency_s, self._rx_free)
        with self._lock:
            for b in data:
                if self._fault(self._drop_next, "rx", self.faults.drop_rate):
                    self.stats["dropped"] += 1
                    continue
                if self._fault(self._corrupt_next, "rx", self.faults.corrupt_rate):
                    self.stats["corrupted"] += 1
                    b ^= 1 << self._rng.randrange(8)
                arrival += bt
                self._rx.append((arrival, b))
        self._rx_free = arrival

    def _send(self, frame: bytes, t_ready: float) -> None:
        out = bytearray()
        with self._lock:
            if self._misnumber_next:
                self._misnumber_next -= 1
                frame = linx.build_response((frame[2] << 8 | frame[3]) ^ 0x8000, frame[4], frame[5:-1])
            for b in frame:
                if self._fault(self._drop_next, "tx", self.faults.drop_rate):
                    self.stats["dropped"] += 1
                    continue
                if self._fault(self._corrupt_next, "tx", self.faults.corrupt_rate):
                    self.stats["corrupted"] += 1
                    b ^= 1 << self._rng.randrange(8)
                out.append(b)
        start = max(t_ready, self._tx_free)
        self._tx_free = start + len(frame) * self._byte_time()
        self._tx.append((self._tx_free + self.latency_s, bytes(out)))

    def _arrived(self, t: float) -> int:
        n = 0
        for arrival, _ in self._rx:
            if arrival > t:
                break
            n += 1
        return n

    def _take(self, n: int) -> bytes:
        return bytes(self._rx.popleft()[1] for _ in range(n))

    def _flush(self, t: float) -> None:
        """The firmware's flush: read and discard every byte available at board time t."""
        self._take(self._arrived(t))

    # --- the firmware's listener loop -----------------------------------------------------------
    def _step(self, now: float) -> None:
        """Consume what has arrived by `now`, exactly as LinxSerialListener::Connected does."""
        while self._busy_until <= now:
            if self._header is None:
                if self._arrived(now) < 2:
                    return
                t = max(self._rx[1][0], self._busy_until)
                sof, size = self._take(2)
                if sof != linx.SOF:
                    self.stats["bad_start"] += 1
                    self._flush(t)
                elif not linx.MIN_COMMAND_SIZE <= size <= linx.MAX_FRAME:
                    self.stats["bad_size"] += 1
                    self._flush(t)
                else:
                    self._header = (size, t + linx.PARTIAL_FRAME_TIMEOUT_S)
                continue
            size, deadline = self._header
            need = size - 2
            if self._arrived(min(now, deadline)) >= need:
                t = max(self._rx[need - 1][0], self._busy_until)
                body = self._take(need)
                self._header = None
                self._process(bytes((linx.SOF, size)) + body, t)
            elif now >= deadline:
                self.stats["partial_timeouts"] += 1
                self._header = None
                self._flush(deadline)
            else:
                return

    def _process(self, frame: bytes, t: float) -> None:
        if linx.checksum(frame[:-1]) != frame[-1]:
            self.stats["bad_checksum"] += 1
            self._flush(t)
            return
        cmd = linx.parse_command(frame)
        self.stats["frames"] += 1
        self.frames.append((t - self.t0, cmd))
        if t > self._plant_t:
            self.plant.advance(t - self._plant_t, self.last_pwm)
            self._plant_t = t
        handler = self._handlers.get(cmd.cmd)
        if handler is not None:
            status, data, busy = handler(cmd.args, t)
        elif cmd.cmd in FIXED_ANSWERS:
            status, data, busy = linx.STATUS_OK, FIXED_ANSWERS[cmd.cmd], 0.0
        else:
            self.stats["unsupported"] += 1
            status, data, busy = linx.STATUS_NOT_SUPPORTED, b"", 0.0
        self._busy_until = t + busy
        self._send(linx.build_response(cmd.packet, status, data), self._busy_until)
        if cmd.cmd == linx.CMD_DISCONNECT:
            self.baud = self.initial_baud       # the listener restarts at its initial rate

    # --- command handlers: (args, board time) -> (status, data, busy seconds) --------------------
    def _set_baud(self, args: bytes, t: float):
        if len(args) != 4:
            return linx.STATUS_UNKNOWN_ERROR, b"", 0.0
        target = int.from_bytes(args, "big")
        self.baud = max([b for b in SUPPORTED_BAUDS if b <= target] or [SUPPORTED_BAUDS[0]])
        return linx.STATUS_OK, b"", linx.SET_BAUD_DELAY_S

    def _record_pwm(self, pins, duties, t: float) -> None:
        frame = dict(zip(pins, duties))
        self.last_pwm.update(frame)
        if len(self.pwm_history) < HISTORY_LIMIT:
            self.pwm_history.append((t - self.t0, frame))

    @staticmethod
    def _check_pins(ai=(), pwm=()) -> int:
        """As gflow's firmware: every argument checked before anything is touched."""
        if len(ai) > MAX_AI_PER_FRAME:
            return linx.STATUS_UNKNOWN_ERROR
        if any(c not in CHANNELS["ai"] for c in ai) or any(p not in CHANNELS["pwm"] for p in pwm):
            return linx.STATUS_DIGITAL_PIN_MISSING
        return linx.STATUS_OK

    def _pwm_set(self, args: bytes, t: float):
        try:
            pins, duties = linx.decode_pwm_duty(args)
        except ValueError:
            return linx.STATUS_UNKNOWN_ERROR, b"", 0.0
        status = self._check_pins(pwm=pins)
        if status == linx.STATUS_OK:
            self._record_pwm(pins, duties, t)
        return status, b"", 0.0

    def _digital_write(self, args: bytes, t: float):
        try:
            pins, values = linx.decode_digital_write(args)
        except ValueError:
            return linx.STATUS_UNKNOWN_ERROR, b"", 0.0
        if any(p not in CHANNELS["dio"] for p in pins):
            return linx.STATUS_DIGITAL_PIN_MISSING, b"", 0.0
        frame = dict(zip(pins, values))
        self.digital_out.update(frame)
        if len(self.digital_history) < HISTORY_LIMIT:
            self.digital_history.append((t - self.t0, frame))
        return linx.STATUS_OK, b"", 0.0

    def _digital_read(self, args: bytes, t: float):
        if any(p not in CHANNELS["dio"] for p in args):
            return linx.STATUS_DIGITAL_PIN_MISSING, b"", 0.0
        # LINX makes each pin an input before reading it: the plant drives the level.
        return linx.STATUS_OK, linx.pack_bits_msb_first([self.plant.digital_level(p) for p in args]), 0.0

    def _read_ai(self, channels, t: float):
        counts = [self.plant.analog_counts(c) for c in channels]
        return linx.encode_analog_values(counts), len(channels) * self.adc_conversion_s

    def _analog_read(self, args: bytes, t: float):
        status = self._check_pins(ai=args)
        if status != linx.STATUS_OK:
            return status, b"", 0.0
        data, busy = self._read_ai(args, t)
        return linx.STATUS_OK, data, busy

    def _exchange(self, args: bytes, t: float):
        try:
            channels, pins, duties = linx.decode_exchange(args)
        except ValueError:
            return linx.STATUS_UNKNOWN_ERROR, b"", 0.0
        status = self._check_pins(ai=channels, pwm=pins)
        if status != linx.STATUS_OK:
            return status, b"", 0.0
        if pins:
            self._record_pwm(pins, duties, t)
        data, busy = self._read_ai(channels, t)
        return linx.STATUS_OK, data, busy

    # --- the thread -----------------------------------------------------------------------------
    def _next_wake(self, now: float) -> float:
        wake = now + IDLE_POLL_S
        if self._tx:
            wake = min(wake, self._tx[0][0])
        if self._unplug_at is not None:
            wake = min(wake, self._unplug_at)
        if self._rx or self._header is not None:
            need = 2 if self._header is None else self._header[0] - 2
            if len(self._rx) >= need:
                wake = min(wake, max(self._rx[need - 1][0], self._busy_until))
            elif self._header is not None:
                wake = min(wake, max(self._header[1], self._busy_until))
        return wake

    def _run(self) -> None:
        """The board thread; an unexpected error unplugs the board (the host sees a lost link)
        and is kept in self.error for stop() to raise."""
        try:
            self._loop()
        except BaseException as exc:
            self.error = exc
            self.unplugged.set()  # before the port goes: whoever sees the link lost sees the unplug
            self._endpoint.close()

    def _loop(self) -> None:
        _reduce_timer_slack()
        ep = self._endpoint
        while not self._stop.is_set():
            now = self.clock()
            if self._unplug_at is not None and now >= self._unplug_at:
                self.unplugged.set()  # before the port goes: whoever sees the link lost sees the unplug
                ep.close()
                return
            while self._tx and self._tx[0][0] <= now:
                ep.write(self._tx.popleft()[1])
            self._step(now)
            wake = self._next_wake(now)
            if self._tx and self._tx[0][0] <= wake:
                # a thread wakes ~50 us late from a timed wait: sleep until just before an
                # answer is due, then spin, so answers leave when the model says
                if wake - self.clock() < SPIN_S:
                    while self.clock() < wake:
                        pass
                    continue
                wake -= SPIN_S
            timeout = max(0.0, wake - self.clock())
            fds = ep.fds() + [self._wake_r]
            readable, _, _ = select.select(fds, [], [], timeout)
            for fd in readable:
                if fd == self._wake_r:
                    os.read(self._wake_r, 64)
                    continue
                data, event = ep.read(fd)
                t_seen = self.clock()
                if event == "connected":
                    self.stats["connections"] += 1
                    self._power_on_reset(t_seen)     # opening a real Nano's port resets it (DTR)
                elif event == "disconnected":
                    self._reset_link(t_seen)
                if data:
                    self._ingest(data, t_seen)

    def describe(self) -> str:
        custom = "with" if self.custom_command else "without"
        return (f"virtual Nano on {self.url}: {self.baud} baud, {self.latency_s * 1000:g} ms latency each way, "
                f"{custom} gflow command 0x{linx.CMD_GFLOW_EXCHANGE:04X}; plant: {self.plant.describe()}")
