"""The virtual Nano: a LINX-speaking Arduino Nano in software, with wire timing, a plant behind its pins and faults on demand."""

from __future__ import annotations

import os
import random
import select
import sys
import threading
import time
from collections import deque
from typing import Callable

from gflow.hardware import linx
from gflow.hardware.endpoints import PtyEndpoint, TcpEndpoint
from gflow.hardware.faults import Faults, parse_fault
from gflow.hardware.nano_commands import (ADC_CONVERSION_S, AI_REFERENCE_UV, API_VERSION, CHANNELS,  # noqa: F401
                                          DEVICE_FAMILY, DEVICE_ID, DEVICE_NAME, DEVICE_NAMES, FIRMWARES,
                                          FIXED_ANSWERS, HISTORY_LIMIT, MAX_AI_PER_FRAME, MAX_BAUD,
                                          SUPPORTED_BAUDS, NanoCommands)
from gflow.hardware.plants import BeamPlant, Plant
from gflow.hardware.stock_linx import STOCK_HEAP_BYTES, ListenerHeap

__all__ = ["VirtualNano", "Faults", "parse_fault", "ADC_CONVERSION_S", "SUPPORTED_BAUDS", "CHANNELS", "FIRMWARES"]

IDLE_POLL_S = 0.05              # longest the board thread sleeps without looking at stop()
SPIN_S = 200e-6                 # an answer due sooner than this is waited for by spinning


def _reduce_timer_slack() -> None:
    """Ask Linux to wake this thread within ~1 us of its deadlines (default slack is 50 us)."""
    if sys.platform.startswith("linux"):
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(29, 1000, 0, 0, 0)   # PR_SET_TIMERSLACK, nanoseconds; failure is harmless


class VirtualNano(NanoCommands):
    """A LINX Nano answering on a pty or TCP port from a background thread.

    firmware: "gflow" (gflow's firmware: the device name says "(gflow 1)", 0xFC00 is its
    exchange, disconnect restarts the link at 9600) or "stock" (stock LINX as it really is: an
    unregistered custom command, 0xFC00 included, gets no answer and restarts the sketch,
    UART back at the starting rate, PWM and pin levels kept; each listener restart, at every
    disconnect, leaks two 64-byte buffers out of heap_bytes, and the restart that finds no RAM
    leaves the board silent until reset(): stock_linx.py). custom_command=False is an older
    spelling of firmware="stock".

    Wire timing: a byte reaches the board latency_ms after the host wrote it plus 10/baud per
    byte (the line is serial), an answer leaves after processing (ADC conversions, the 1 s of
    set-baud) and reaches the host its wire time plus latency_ms later. The plant is advanced
    by the wall-clock time between requests. Records pwm_history [(t, {pin: duty})],
    last_pwm, digital_history, frames [(t, Command)] and counters in stats.
    """

    def __init__(self, listen: str = "pty", baud: int = linx.DEFAULT_BAUD, latency_ms: float = 1.0,
                 plant: Plant | None = None, *, firmware: str | None = None, custom_command: bool | None = None,
                 faults: Faults | None = None, heap_bytes: int = STOCK_HEAP_BYTES,
                 adc_conversion_s: float = ADC_CONVERSION_S, clock: Callable[[], float] = time.monotonic):
        if baud not in SUPPORTED_BAUDS:
            raise ValueError(f"virtual Nano baud {baud} is not one the Nano supports: {SUPPORTED_BAUDS}")
        if listen != "pty" and not listen.startswith("tcp://"):
            raise ValueError(f"listen must be 'pty' or 'tcp://HOST:PORT', got {listen!r}")
        self.listen = listen
        self.initial_baud = self.baud = baud
        self.latency_s = latency_ms / 1000.0
        self.plant = plant if plant is not None else BeamPlant()
        if firmware is None:
            firmware = "stock" if custom_command is False else "gflow"
        elif custom_command is not None and custom_command != (firmware == "gflow"):
            raise ValueError(f"custom_command={custom_command} contradicts firmware={firmware!r}")
        if firmware not in FIRMWARES:
            raise ValueError(f"firmware must be one of {', '.join(FIRMWARES)}, got {firmware!r}")
        self.firmware = firmware
        self.custom_command = firmware == "gflow"
        self.heap = ListenerHeap(heap_bytes)
        self.silent = False
        self._reset_requested = False
        self._reset_done = threading.Event()
        self._answers = {**FIXED_ANSWERS, linx.CMD_GET_DEVICE_NAME: DEVICE_NAMES[firmware]}
        self.faults = faults or Faults()
        self.adc_conversion_s = adc_conversion_s
        self.clock = clock
        self._rng = random.Random(self.faults.seed)
        self._lock = threading.Lock()
        self._drop_next = {"rx": 0, "tx": 0}
        self._corrupt_next = {"rx": 0, "tx": 0}
        self._misnumber_next = 0
        self._skip = {(kind, d): 0 for kind in ("drop", "corrupt") for d in ("rx", "tx")}
        self._stall_until = -1.0
        self._unplug_at: float | None = None
        self.pwm_history: list[tuple[float, dict[int, int]]] = []
        self.digital_history: list[tuple[float, dict[int, int]]] = []
        self.frames: deque[tuple[float, linx.Command]] = deque(maxlen=HISTORY_LIMIT)
        self.last_pwm: dict[int, int] = {pin: 0 for pin in CHANNELS["pwm"]}
        self.digital_out: dict[int, int] = {}
        self.stats = dict(frames=0, bad_start=0, bad_size=0, bad_checksum=0, partial_timeouts=0,
                          unsupported=0, dropped=0, corrupted=0, stalled_bytes=0, connections=0,
                          restarts=0, listener_starts=0, ignored_bytes=0)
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
        if self.custom_command:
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
        self._boot()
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
    def drop_next(self, n: int = 1, direction: str = "rx", after: int = 0) -> None:
        """Lose n bytes the board receives ('rx') or sends ('tx'), once `after` more have passed."""
        with self._lock:
            self._drop_next[direction] += n
            self._skip[("drop", direction)] = after

    def corrupt_next(self, n: int = 1, direction: str = "rx", after: int = 0) -> None:
        """Flip a bit in each of n bytes received ('rx') or sent ('tx'), once `after` more have passed."""
        with self._lock:
            self._corrupt_next[direction] += n
            self._skip[("corrupt", direction)] = after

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

    def _boot(self) -> None:
        """The sketch starts: a fresh heap, and the listener's first start."""
        self.heap.reset()
        self.silent = False
        self._listener_start()

    def _listener_start(self) -> None:
        """The listener (re)starts at its starting rate; stock LINX allocates its buffers anew."""
        self.baud = self.initial_baud
        self.stats["listener_starts"] += 1
        if self.firmware == "stock" and not self.heap.start():
            self.silent = True          # malloc failed: the listener has no buffers and answers nothing

    def _power_on_reset(self, t: float) -> None:
        if t > self._plant_t:
            self.plant.advance(t - self._plant_t, self.last_pwm)
            self._plant_t = t
        self.last_pwm = {pin: 0 for pin in self.last_pwm}
        self.digital_out.clear()
        self._reset_link(t)
        self._boot()

    def reset(self, timeout_s: float = 2.0) -> None:
        """Press the reset button: outputs off, RAM and link as at power-on. Returns once the
        board's thread has done it."""
        self._reset_done.clear()
        self._reset_requested = True
        os.write(self._wake_w, b"x")
        if not self._reset_done.wait(timeout_s):
            raise RuntimeError(f"the virtual Nano on {self.url} did not reset within {timeout_s:g} s")

    def _restart_sketch(self, t: float) -> None:
        """Stock LINX on an unregistered custom command: a jump through a null pointer to the
        reset vector. The sketch starts again (heap cleared, UART at its starting rate, what was
        queued in or out lost) but the timer and port registers keep their values: the PWM
        duties and pin levels stay as they were."""
        self.stats["restarts"] += 1
        self._reset_link(t)
        self._boot()

    def _fault(self, table: dict, direction: str, rate: float) -> bool:
        if table[direction] > 0:
            key = ("drop" if table is self._drop_next else "corrupt", direction)
            if self._skip[key] > 0:
                self._skip[key] -= 1
                return False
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
        if self.silent:
            n = self._arrived(now)
            self.stats["ignored_bytes"] += n
            self._take(n)
            return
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
        elif cmd.cmd in self._answers:
            status, data, busy = linx.STATUS_OK, self._answers[cmd.cmd], 0.0
        elif cmd.cmd >= linx.CMD_CUSTOM_FIRST and self.firmware == "stock":
            self._restart_sketch(t)     # no answer: the sketch is starting again
            return
        else:
            self.stats["unsupported"] += 1
            status, data, busy = linx.STATUS_NOT_SUPPORTED, b"", 0.0
        self._busy_until = t + busy
        self._send(linx.build_response(cmd.packet, status, data), self._busy_until)
        if cmd.cmd == linx.CMD_DISCONNECT:
            self._listener_start()              # after the answer, at the rate it went out at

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
            if self._reset_requested:
                self._reset_requested = False
                self._power_on_reset(now)
                self._reset_done.set()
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
        if self.firmware == "gflow":
            firmware = f"gflow's firmware (0x{linx.CMD_GFLOW_EXCHANGE:04X} exchange)"
        else:
            firmware = (f"stock LINX firmware (restarts on a custom command; RAM for "
                        f"{self.heap.starts_that_fit} listener starts without a reset)")
        return (f"virtual Nano on {self.url}: {firmware}, {self.baud} baud, {self.latency_s * 1000:g} ms latency "
                f"each way; plant: {self.plant.describe()}")
