"""The devices of a real-time run and the hardware blocks bound to them: what each tick reads and writes, with one read and one write exchange per device.

A tick of a real-time run (gflow/hardware/realtime.py) goes:

1. `before_hit` for every device: write the NEXT_TICK commands computed at the previous
   tick and read the inputs, in ONE frame where the board has gflow's 0xFC00 (else a PWM
   set, then an analog read); the readings are handed in to the input blocks' state;
2. the diagram's sample hit at the tick: the input blocks output their readings, the output
   blocks put their new command (a signed duty, a level) in their state;
3. `after_hit` for every device: write the AT_ONCE commands (PWM set, digital write).

So a device with only NEXT_TICK outputs costs one round trip a tick, one with AT_ONCE
outputs two (read, then write). On every way out `safe_stop` sends every output its
declared safe value (PWM 0, level 0), before `close`. What a block asks of its device is
its IODecl (gflow/iodecl.py); nothing here knows a block type.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from dataclasses import dataclass

from gflow.errors import DeviceTimeout, HardwareError, SimulationError
from gflow.hardware.device_config import DeviceConfig
from gflow.hardware.link import DEFAULT_RETRIES, RETRY_GAP_S
from gflow.hardware.transport import DEFAULT_TIMEOUT_S
from gflow.iodecl import ANALOG_IN, DIGITAL_OUT, PWM_OUT, IODecl
from gflow.samplegrid import SampleGrid

SAFE_STOP_BUDGET_S = 2.0        # how long the outputs are tried to be set safe at the end of a run
REOPEN_GAP_S = 0.2              # between attempts to reach a lost board again


def stall_ridden_out_s(timeout_s: float = DEFAULT_TIMEOUT_S, retries: int = DEFAULT_RETRIES,
                       command_wire_s: float = 0.0) -> float:
    """The longest stall of a board (answering nothing, losing what it receives) that a request
    is sure to ride out: retries x max(timeout_s, RETRY_GAP_S), less a command's wire time.

    How: after a silent attempt the client resends once its timeout has passed (never sooner
    than RETRY_GAP_S, the board's partial-frame timeout and then some), retries times; a board
    listening again when the last resend reaches it answers it. A board that goes silent as a
    command's last byte reaches it has spent that command's wire time of the stall before the
    first attempt's clock started: hence the less. Once a session knows its round trips, the
    client also sends one early resend after a silence of a few round trips (gflow/hardware/
    link.py), which adds up to one more timeout to what is ridden out (stall_fatal_s). With
    the client's defaults (3 retries of 0.5 s) this is 1.5 s."""
    return retries * max(timeout_s, RETRY_GAP_S) - command_wire_s


def stall_fatal_s(timeout_s: float = DEFAULT_TIMEOUT_S, retries: int = DEFAULT_RETRIES) -> float:
    """The stall, counted from the first command it swallows, past which a request surely ends
    in DeviceTimeout: (1 + retries) x max(timeout_s, RETRY_GAP_S), the retries and at most
    one early resend (which comes before its timeout) all lost. 2 s with the defaults."""
    return (1 + retries) * max(timeout_s, RETRY_GAP_S)


@dataclass
class BoundIO:
    """A hardware block in a compiled run: its declaration, its sample grid, and its slot
    Z[a:b] in the discrete state, where its readings are handed in or its command taken out."""

    name: str
    type_name: str
    decl: IODecl
    slot: tuple[int, int]
    grid: SampleGrid
    sent: float | None = None   # a digital output: the level last written

    def due(self, t: float) -> bool:
        """Whether t is one of this block's sample hits (a slower block talks every few ticks)."""
        return self.grid.is_hit(t)

    def hand_in(self, Z, values) -> None:
        """Give an input block the tick's readings: its state, which it outputs at its hit."""
        a, b = self.slot
        Z[a:b] = values

    def command(self, Z, t: float) -> float:
        """An output block's command, as its last hit computed it (E311 when not finite)."""
        value = float(Z[self.slot[0]])
        if not math.isfinite(value):
            raise SimulationError(f"its command is {value}: nothing can be sent to device '{self.decl.device}'",
                                  t=t, block=self.name, code="E311")
        return value


def _duty_map(commands) -> dict[int, int]:
    """pin -> duty of (pins, signed duty) pairs: one pin takes the duty, two take + on the first
    and - on the second (a dual-PWM driver such as the MDD3A)."""
    duties: dict[int, int] = {}
    for pins, value in commands:
        s = int(value)
        if len(pins) == 2:
            duties[pins[0]], duties[pins[1]] = (s, 0) if s >= 0 else (0, -s)
        else:
            duties[pins[0]] = s
    return duties


class RunHook:
    """What the real-time runner calls around each tick, in its device list's order: opened
    before the first tick, before_hit/after_hit at every tick with I/O, safe_stop on every way
    out, closed last. Every method does nothing here; a hook overrides what it needs."""

    name = "hook"
    paced_by_hardware = False   # whether a run with this hook must go at real time (a board does)

    def open(self) -> None:
        pass

    def before_hit(self, Z, t: float) -> None:
        pass

    def after_hit(self, Z, t: float) -> None:
        pass

    def safe_stop(self) -> str | None:
        """Send every output its safe value; None when done, else why it could not be."""
        return None

    def close(self) -> None:
        pass

    def describe(self) -> str:
        return self.name

    def summary(self) -> str:
        return self.describe()


class Device(RunHook):
    """A board the real-time runner drives; subclasses talk one protocol."""

    paced_by_hardware = True

    def __init__(self, config: DeviceConfig, blocks: list[BoundIO]):
        self.config = config
        self.name = config.name
        self.blocks = blocks
        self.outputs_zeroed: bool | None = None   # after safe_stop: True, or False when it could not

    def open(self) -> None:
        raise NotImplementedError

    def describe(self) -> str:
        return f"device '{self.name}' ({self.config.protocol}, {self.config.port})"


class _Worker:
    """Runs one job at a time off the loop's thread, so that a tick's same_tick write (a round
    trip of a few ms spent waiting for the board) overlaps the integration to the next tick."""

    def __init__(self, name: str):
        self._jobs: queue.Queue = queue.Queue(maxsize=1)
        self._idle = threading.Event()
        self._idle.set()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            job = self._jobs.get()
            if job is None:
                return
            try:
                job()
            except BaseException as exc:  # noqa: BLE001 - handed to the loop's thread by wait()
                self._error = exc
            finally:
                self._idle.set()

    def submit(self, job) -> None:
        self.wait()
        self._idle.clear()
        self._jobs.put(job)

    def wait(self) -> None:
        """Until the job in flight is done; re-raises what it raised."""
        self._idle.wait()
        error, self._error = self._error, None
        if error is not None:
            raise error

    def stop(self) -> None:
        self._idle.wait()
        self._jobs.put(None)
        self._thread.join(timeout=1.0)


def _channels(analog: list[BoundIO]) -> list[int]:
    """The analog channels these blocks read, each once, in the order they first appear."""
    channels: list[int] = []
    for b in analog:
        for c in b.decl.channels:
            if c not in channels:
                channels.append(c)
    return channels


def _due(blocks: list[BoundIO], t: float) -> list[BoundIO]:
    return [b for b in blocks if b.due(t)]


def _of(blocks: list[BoundIO], kind: str, next_tick: bool | None = None) -> list[BoundIO]:
    return [b for b in blocks if b.decl.kind == kind and (next_tick is None or b.decl.next_tick == next_tick)]


class LinxDevice(Device):
    """A LINX board (stock LINX firmware or gflow's): analog inputs, PWM and digital outputs."""

    def __init__(self, config: DeviceConfig, blocks: list[BoundIO]):
        super().__init__(config, blocks)
        self.client = None
        self.analog = _of(blocks, ANALOG_IN)
        self.pwm_next, self.pwm_same = _of(blocks, PWM_OUT, True), _of(blocks, PWM_OUT, False)
        self.dig_next, self.dig_same = _of(blocks, DIGITAL_OUT, True), _of(blocks, DIGITAL_OUT, False)
        self.channels = _channels(self.analog)
        self._scale = {b.name: 1.0 for b in self.analog}
        self.pwm_pins = sorted({pin for b in self.pwm_next + self.pwm_same for pin in b.decl.channels})
        self.digital_pins = sorted({pin for b in self.dig_next + self.dig_same for pin in b.decl.channels})
        self.reopened = 0
        self.zeroed_by: str | None = None   # after safe_stop: 'pwm' (duty 0) or 'digital' (pins written LOW)
        self._session = None                # (LinkStats, exchange used) of the run's session, kept once it ends
        self._worker: _Worker | None = None

    def _open_client(self):
        from gflow.hardware.client import LinxClient
        from gflow.hardware.linx import DEFAULT_BAUD
        c = self.config
        kwargs = dict(boot_wait_s=c.boot_wait_s, name=self.name, custom_command=c.custom_command)
        if c.timeout_s is not None:
            kwargs["timeout_s"] = c.timeout_s
        if c.retries is not None:
            kwargs["retries"] = c.retries
        negotiate = True if c.baud is None else (False if c.baud == DEFAULT_BAUD else c.baud)
        return LinxClient.open(c.port, DEFAULT_BAUD, negotiate_baud=negotiate, **kwargs)

    def open(self) -> None:
        self.client = self._open_client()
        self._session = (self.client.stats, self.client.exchange_supported)
        if self.pwm_same or self.dig_same:
            self._worker = _Worker(f"gflow {self.name} writes")
        ref = self.client.info.ai_reference_uv * 1e-6
        self._scale = {b.name: ref / b.decl.full_scale if b.decl.full_scale else 1.0 for b in self.analog}

    def _duties(self, blocks, Z, t) -> dict[int, int]:
        return _duty_map((b.decl.channels, b.command(Z, t)) for b in blocks)

    def _levels(self, blocks, Z, t) -> dict[int, int]:
        levels = {}
        for b in blocks:
            level = b.command(Z, t)
            if level != b.sent:
                levels.update({pin: int(level) for pin in b.decl.channels})
                b.sent = level
        return levels

    def _wait_writes(self) -> None:
        """The previous tick's same_tick writes must be done (and have succeeded) first."""
        if self._worker is not None:
            self._worker.wait()

    def _timeout_retries(self) -> tuple[float, int]:
        """The requests' timeout and retries: the entry's, else the client's defaults."""
        c = self.config
        return (DEFAULT_TIMEOUT_S if c.timeout_s is None else c.timeout_s,
                DEFAULT_RETRIES if c.retries is None else c.retries)

    def stall_budget_s(self) -> float:
        """How long this device's board may stall and the run go on (stall_ridden_out_s with the
        entry's timeout and retries, less the wire time of the longest command a tick sends)."""
        from gflow.hardware import linx
        c = self.config
        timeout, retries = self._timeout_retries()
        baud = self.client.baud if self.client is not None else (c.baud or linx.DEFAULT_BAUD)
        longest = linx.build_command(0, linx.CMD_GFLOW_EXCHANGE,     # no shorter than a PWM set or a read
                                     linx.encode_exchange(self.channels, self.pwm_pins, [0] * len(self.pwm_pins)))
        return stall_ridden_out_s(timeout, retries, linx.wire_time_s(len(longest), baud))

    def _explained(self, exc: DeviceTimeout) -> DeviceTimeout:
        """A request's DeviceTimeout, with how long a stall the run would have ridden out and what to change."""
        timeout, retries = self._timeout_retries()
        text = str(exc).removeprefix(f"error[{exc.code}]: device '{exc.device}': ")
        return DeviceTimeout(f"{text}; the board was silent longer than the {self.stall_budget_s():.3g} s a run "
                             f"is sure to ride out ({retries} retries x {timeout:g} s timeout); for a board that stalls "
                             "longer, raise `retries` or `timeout` in its device entry", device=self.name)

    def before_hit(self, Z, t: float) -> None:
        """At a tick, before the diagram's hits: the next_tick writes and the analog reads due now
        (one 0xFC00 frame where the board has it and there is a PWM duty to send; a plain analog
        read, the shorter frame, when there is none)."""
        try:
            self._tick_io(Z, t)
        except DeviceTimeout as exc:
            raise self._explained(exc) from exc

    def _tick_io(self, Z, t: float) -> None:
        self._wait_writes()
        client = self.client
        dig_next = _due(self.dig_next, t)
        if dig_next:
            levels = self._levels(dig_next, Z, t)
            if levels:
                client.digital_write(levels)
        pwm_next = _due(self.pwm_next, t)
        duties = self._duties(pwm_next, Z, t) if pwm_next else None
        analog = _due(self.analog, t)
        channels = self.channels if len(analog) == len(self.analog) else _channels(analog)
        if duties:
            counts = client.exchange(channels, pwm=duties)
        elif channels:
            counts = client.analog_read(channels)
        if channels:
            for b in analog:
                scale = self._scale[b.name]
                b.hand_in(Z, [(counts[channels.index(c)] + b.decl.offset) * scale for c in b.decl.channels])

    def after_hit(self, Z, t: float) -> None:
        """After the hits: the same_tick writes due now, in flight while the loop integrates on."""
        pwm_same, dig_same = _due(self.pwm_same, t), _due(self.dig_same, t)
        duties = self._duties(pwm_same, Z, t) if pwm_same else None
        levels = self._levels(dig_same, Z, t) if dig_same else None
        if not duties and not levels:
            return
        client = self.client

        def write():
            if duties:
                client.pwm_set(duties)
            if levels:
                client.digital_write(levels)

        self._worker.submit(write)  # in flight while the loop integrates to the next tick

    def _lost(self) -> bool:
        return self.client is None or getattr(self.client, "_lost", False) or getattr(self.client, "_port", 1) is None

    def safe_stop(self) -> str | None:
        if not self.pwm_pins and not self.digital_pins:
            self.outputs_zeroed = True
            return None
        problem = None
        if self._worker is not None:
            try:
                self._worker.wait()     # a write in flight must land before the zeros, not after
            except HardwareError as exc:
                problem = exc
        deadline = time.monotonic() + SAFE_STOP_BUDGET_S
        while True:
            try:
                if self._lost():
                    self._reopen()
                if self.pwm_pins:
                    self._safe_pwm()
                if self.digital_pins:
                    self.client.digital_write({pin: int(b.decl.safe) for b in self.dig_next + self.dig_same
                                               for pin in b.decl.channels})
                self.outputs_zeroed = True
                return None
            except HardwareError as exc:
                problem = exc
            if time.monotonic() + REOPEN_GAP_S >= deadline:
                break
            time.sleep(REOPEN_GAP_S)
        self.outputs_zeroed = False
        return (f"could not set the outputs of device '{self.name}' to 0 within {SAFE_STOP_BUDGET_S:g} s "
                f"({problem}); the board keeps its last outputs until it resets or loses power")

    def _safe_pwm(self) -> None:
        """Every PWM output to its safe duty: the 0s by the client's safe_zero (duty 0, or the pins
        written LOW where the board refuses that), any other in one PWM frame."""
        blocks = self.pwm_next + self.pwm_same
        zero = sorted({pin for b in blocks if b.decl.safe == 0 for pin in b.decl.channels})
        other = _duty_map((b.decl.channels, b.decl.safe) for b in blocks if b.decl.safe != 0)
        if zero:
            self.zeroed_by = self.client.safe_zero(zero)
        if other:
            self.client.pwm_set(other)

    def _reopen(self) -> None:
        """The link was lost: open a new session (a real Nano resets on open, outputs off)."""
        old, self.client = self.client, None
        if old is not None:
            try:
                old.close()
            except HardwareError:
                pass    # the port is gone already
        self.client = self._open_client()
        self.reopened += 1

    def close(self) -> None:
        if self._worker is not None:
            try:
                self._worker.wait()
            except HardwareError:
                pass    # reported by safe_stop or the loop already
            self._worker.stop()
            self._worker = None
        if self.client is not None:
            try:
                self.client.close()
            except HardwareError:
                pass    # closing a lost link: nothing left to do
            self.client = None

    def describe(self) -> str:
        return f"device '{self.name}' (LINX on {self.config.port})"

    @property
    def link_stats(self):
        """The run's session's LinkStats (frames, retries, round trips): also after close and after
        a lost link (not those of a session opened again to set the outputs to 0); None before open."""
        return self._session[0] if self._session is not None else None

    def frames_a_tick(self, exchange_supported) -> str:
        """What a tick sends, e.g. '1 frame a tick: 0xFC00 (PWM set + analog read)'."""
        parts = []
        if self.dig_next:
            parts.append("digital write (when a level changes)")
        if self.pwm_next and exchange_supported:
            what = " + ".join(w for w, on in (("PWM set", self.pwm_next), ("analog read", self.channels)) if on)
            parts.append(f"0xFC00 ({what})")
        else:   # nothing to write with the read: the plain analog read is the shorter frame
            parts += [w for w, on in (("PWM set", self.pwm_next), ("analog read", self.channels)) if on]
        if self.pwm_same:
            parts.append("PWM set")
        if self.dig_same:
            parts.append("digital write (when a level changes)")
        n = sum(1 for p in parts if "when" not in p)
        slower = len({b.grid.period for b in self.blocks}) > 1
        most = "at most " if slower else ""  # a slower block's frames go out every few ticks
        return f"{most}{n} frame{'s' if n != 1 else ''} a tick: {', then '.join(parts) or 'none'}"

    def summary(self) -> str:
        """What the run's session did (kept after a lost link), and how the outputs were zeroed
        where that was not the usual PWM 0."""
        if self._session is None:
            return self.describe() + ": not opened"
        stats, exchange = self._session
        text = f"{self.describe()}: {self.frames_a_tick(exchange)}; {stats.summary()}"
        if self.reopened:
            text += "; the link was lost: a new session was opened to set the outputs to 0"
        if self.zeroed_by == "digital":
            pins = ", ".join(f"D{p}" for p in self.pwm_pins)
            text += f"; the board refused PWM duty 0: {pins} written LOW by digital write instead"
        return text
