"""Binding a diagram's hardware blocks to its devices: what each real-time tick reads and writes, with one read and one write exchange per device.

A tick of a real-time run (gflow/realtime.py) goes:

1. `before_hit` for every device: write the next_tick commands computed at the previous tick
   and read the inputs, in ONE frame where the board has gflow's 0xFC00 (else a PWM set,
   then an analog read); the readings land in the input blocks' `values` arrays;
2. the diagram's sample hit at the tick: the input blocks output their readings, the output
   blocks put their new command (a signed duty, a level) in their state;
3. `after_hit` for every device: write the same_tick commands (PWM set, digital write).

So a device with only next_tick outputs costs one round trip a tick, one with same_tick
outputs two (read, then write). On every way out `safe_stop` sets every PWM pin and
digital output of the device to 0, before `close`.
"""

from __future__ import annotations

import math
import queue
import re
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from gflow.block import Params
from gflow.errors import NOWHERE, DeviceTimeout, HardwareError, Pos, SimulationError
from gflow.hardware.transport import E_PORT_LOST

PROTOCOLS = ("linx", "serial")
DEVICE_KEYS = ("protocol", "port", "baud", "timeout", "retries", "boot_wait", "custom_command", "doc")
SERIAL_DEFAULT_BAUD = 9600
SAFE_STOP_BUDGET_S = 2.0        # how long the outputs are tried to be set to 0 at the end of a run
REOPEN_GAP_S = 0.2              # between attempts to reach a lost board again
SERIAL_FIELD_RE = re.compile(r"[,;\s]+")
READ_CHUNK = 4096
MAX_LINE_BUFFER = 65536


@dataclass
class DeviceConfig:
    """A checked `devices:` entry (port possibly overridden by --device)."""

    name: str
    protocol: str = "linx"
    port: str | None = None
    baud: int | None = None             # linx: the rate to switch to (None: the board's maximum)
    timeout_s: float | None = None      # linx: per request (None: the client's default)
    retries: int | None = None
    boot_wait_s: float | None = None    # None: 2 s for a device path, 0 for a URL or a pty
    custom_command: bool = True         # linx: use gflow's 0xFC00 where the board has it
    pos: Pos = NOWHERE


def collect_entries(diagram, target: str = "hardware") -> dict[str, tuple[dict, Pos]]:
    """Every `devices:` entry in the diagram and the subsystems it uses under target; an
    entry in an including diagram wins over one of the same name in a part it includes."""
    found: dict[str, tuple[dict, Pos]] = {}

    def walk(d, seen):
        if id(d) in seen:
            return
        seen.add(id(d))
        for name, entry in d.devices.items():
            found.setdefault(name, (entry, d.device_pos.get(name, d.pos)))
        for spec in d.blocks.values():
            chosen = spec.hardware if (target == "hardware" and spec.hardware is not None) else spec
            if chosen.subsystem is not None:
                walk(chosen.subsystem, seen)

    walk(diagram, set())
    return found


def parse_device(name: str, entry: dict, pos: Pos, url: str | None = None):
    """(DeviceConfig, [(pos, what, why, fix)]) of one `devices:` entry; url overrides its port."""
    from gflow.errors import did_you_mean
    from gflow.loader import INVALID
    from gflow.params import ParamTypeError, to_float

    problems = []
    cfg = DeviceConfig(name, pos=pos)

    def where(key):
        v = entry.get(key)
        return getattr(v, "pos", pos) if v is not None else pos

    for key, v in entry.items():
        if key not in DEVICE_KEYS:
            problems.append((getattr(v, "key_pos", None) or getattr(v, "pos", pos), f"unknown key '{key}' in device '{name}'",
                             "a device entry has: " + ", ".join(DEVICE_KEYS), did_you_mean(key, DEVICE_KEYS) or
                             f"remove '{key}'"))
    values = {k: v.value for k, v in entry.items() if k in DEVICE_KEYS and v.value is not INVALID}
    protocol = values.get("protocol", "linx")
    if protocol not in PROTOCOLS:
        problems.append((where("protocol"), f"device '{name}': unknown protocol {protocol!r}",
                         "gflow talks linx (a LINX board: stock LINX or gflow's firmware) or serial (text lines)",
                         did_you_mean(str(protocol), PROTOCOLS) or "write protocol: linx"))
    else:
        cfg.protocol = protocol
    port = url if url is not None else values.get("port")
    if port is not None and (not isinstance(port, str) or not port.strip()):
        problems.append((where("port"), f"device '{name}': port must be a device path or URL, got {port!r}", "",
                         "write e.g. port: /dev/ttyUSB0 or port: socket://127.0.0.1:5555"))
    else:
        cfg.port = port.strip() if isinstance(port, str) else None
    for key, attr, kind, ok, text in (
            ("baud", "baud", int, lambda v: v > 0, "a positive whole number, e.g. 115200"),
            ("timeout", "timeout_s", float, lambda v: v > 0, "a positive number of seconds, e.g. 0.25"),
            ("retries", "retries", int, lambda v: v >= 0, "a whole number >= 0, e.g. 2"),
            ("boot_wait", "boot_wait_s", float, lambda v: v >= 0, "a number of seconds >= 0, e.g. 2.0")):
        if key not in values:
            continue
        raw = values[key]
        try:
            if isinstance(raw, bool):
                raise ParamTypeError("a boolean")
            num = to_float(raw)
            if kind is int and num != int(num):
                raise ParamTypeError("not whole")
            num = kind(num)
            if not ok(num):
                raise ParamTypeError("out of range")
        except (ParamTypeError, ValueError, OverflowError):
            problems.append((where(key), f"device '{name}': bad {key} {raw!r}", "", f"write {key}: {text}"))
            continue
        setattr(cfg, attr, num)
    if "custom_command" in values:
        if isinstance(values["custom_command"], bool):
            cfg.custom_command = values["custom_command"]
        else:
            problems.append((where("custom_command"), f"device '{name}': custom_command must be true or false", "",
                             "write custom_command: false to never use gflow's 0xFC00"))
    if cfg.port is None:
        problems.append((pos, f"device '{name}' has no port", "a hardware run opens the device's port",
                         f"add 'port: /dev/ttyUSB0' to the device, or run with --device {name}=URL"))
    return cfg, problems


@dataclass
class BoundBlock:
    """A hardware block in a compiled run: its atom, its parameters (with `values` for an
    input block) and, for an output block, where its command is in the discrete state."""

    index: int
    name: str
    kind: str
    params: Params
    z: int | None = None
    sent: float | None = None   # digital_out: the level last written
    period: float = 0.0         # its sample time; 0: every tick
    offset: float = 0.0

    def due(self, t: float) -> bool:
        """Whether t is one of this block's sample hits (a slower block talks every few ticks)."""
        if not self.period:
            return True
        k = round((t - self.offset) / self.period)
        return k >= 0 and abs(t - (self.offset + k * self.period)) <= 1e-9 * max(self.period, abs(t))


def _due(blocks: list[BoundBlock], t: float) -> list[BoundBlock]:
    return [b for b in blocks if b.due(t)]


def _bound_params(params: Params) -> Params:
    p = Params(**params.as_dict())
    if "values" in p:
        p.values = np.array(p.values, dtype=float)  # the device's own array, filled each tick
    return p


class Device:
    """What the real-time runner drives; subclasses talk one protocol."""

    def __init__(self, config: DeviceConfig, blocks: list[BoundBlock]):
        self.config = config
        self.name = config.name
        self.blocks = blocks
        self.outputs_zeroed: bool | None = None   # after safe_stop: True, or False when it could not

    def open(self) -> None:
        raise NotImplementedError

    def before_hit(self, Z, t: float) -> None:
        pass

    def after_hit(self, Z, t: float) -> None:
        pass

    def safe_stop(self) -> str | None:
        """Drive every output to 0; None when done, else why it could not be."""
        return None

    def close(self) -> None:
        pass

    def describe(self) -> str:
        return f"device '{self.name}' ({self.config.protocol}, {self.config.port})"

    def summary(self) -> str:
        return self.describe()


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


def _command(Z, b: BoundBlock, t: float) -> float:
    value = float(Z[b.z])
    if not math.isfinite(value):
        raise SimulationError(f"its command is {value}: nothing can be sent to device '{b.params.device}'",
                              t=t, block=b.name, code="E311")
    return value


def _channels(analog: list[BoundBlock]) -> list[int]:
    """The analog channels these blocks read, each once, in the order they first appear."""
    channels: list[int] = []
    for b in analog:
        for c in b.params.channel_list:
            if c not in channels:
                channels.append(c)
    return channels


class LinxDevice(Device):
    """A LINX board (stock LINX firmware or gflow's): analog_in, pwm_out, digital_out."""

    def __init__(self, config: DeviceConfig, blocks: list[BoundBlock]):
        super().__init__(config, blocks)
        self.client = None
        self.analog = [b for b in blocks if b.kind == "analog_in"]
        self.pwm_next = [b for b in blocks if b.kind == "pwm_out" and b.params.delayed]
        self.pwm_same = [b for b in blocks if b.kind == "pwm_out" and not b.params.delayed]
        self.dig_next = [b for b in blocks if b.kind == "digital_out" and b.params.delayed]
        self.dig_same = [b for b in blocks if b.kind == "digital_out" and not b.params.delayed]
        self.channels = _channels(self.analog)
        self._scale = {b.name: 1.0 for b in self.analog}
        self.pwm_pins = sorted({pin for b in self.pwm_next + self.pwm_same for pin in b.params.pin_list})
        self.digital_pins = sorted({int(b.params.pin) for b in self.dig_next + self.dig_same})
        self.reopened = 0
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
        if self.pwm_same or self.dig_same:
            self._worker = _Worker(f"gflow {self.name} writes")
        ref = self.client.info.ai_reference_uv * 1e-6
        self._scale = {b.name: ref / b.params.divisor if b.params.unit == "volts" else 1.0 for b in self.analog}

    @property
    def combined(self) -> bool:
        """Whether a tick's read and next_tick writes go in one 0xFC00 frame."""
        return bool(self.client is not None and self.client.exchange_supported)

    def _duties(self, blocks, Z, t) -> dict[int, int]:
        duties: dict[int, int] = {}
        for b in blocks:
            s = int(_command(Z, b, t))
            pins = b.params.pin_list
            if len(pins) == 2:
                duties[pins[0]], duties[pins[1]] = (s, 0) if s >= 0 else (0, -s)
            else:
                duties[pins[0]] = s
        return duties

    def _levels(self, blocks, Z, t) -> dict[int, int]:
        levels = {}
        for b in blocks:
            level = _command(Z, b, t)
            if level != b.sent:
                levels[int(b.params.pin)] = int(level)
                b.sent = level
        return levels

    def _wait_writes(self) -> None:
        """The previous tick's same_tick writes must be done (and have succeeded) first."""
        if self._worker is not None:
            self._worker.wait()

    def before_hit(self, Z, t: float) -> None:
        """At a tick, before the diagram's hits: the next_tick writes and the analog reads due now."""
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
        if channels or duties:
            counts = client.exchange(channels, pwm=duties)
            for b in analog:
                vals, scale = b.params.values, self._scale[b.name]
                for n, c in enumerate(b.params.channel_list):
                    vals[n] = counts[channels.index(c)] * scale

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
                    self.client.pwm_set({pin: 0 for pin in self.pwm_pins})
                if self.digital_pins:
                    self.client.digital_write({pin: 0 for pin in self.digital_pins})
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

    def _reopen(self) -> None:
        """The link was lost: open a new session (a real Nano resets on open, outputs off)."""
        old, self.client = self.client, None
        if old is not None:
            try:
                old.close()
            except HardwareError:
                pass    # the port is gone already
        self.reopened += 1
        self.client = self._open_client()

    def close(self) -> None:
        if self._worker is not None:
            try:
                self._worker.wait()
            except HardwareError:
                pass    # reported by safe_stop or the loop already
            self._worker.stop()
            self._worker = None
        if self.client is not None:
            self._last = (self.client.stats, self.client.exchange_supported)
            try:
                self.client.close()
            except HardwareError:
                pass    # closing a lost link: nothing left to do
            self.client = None

    def describe(self) -> str:
        return f"device '{self.name}' (LINX on {self.config.port})"

    @property
    def link_stats(self):
        """The session's LinkStats (frames, retries, round trips), also after close."""
        if self.client is not None:
            return self.client.stats
        return self._last[0] if hasattr(self, "_last") else None

    def frames_a_tick(self, exchange_supported) -> str:
        """What a tick sends, e.g. '1 frame a tick: 0xFC00 (PWM set + analog read)'."""
        parts = []
        if self.dig_next:
            parts.append("digital write (when a level changes)")
        if self.channels or self.pwm_next:
            if exchange_supported:
                what = " + ".join(w for w, on in (("PWM set", self.pwm_next), ("analog read", self.channels)) if on)
                parts.append(f"0xFC00 ({what})")
            else:
                parts += [w for w, on in (("PWM set", self.pwm_next), ("analog read", self.channels)) if on]
        if self.pwm_same:
            parts.append("PWM set")
        if self.dig_same:
            parts.append("digital write (when a level changes)")
        n = sum(1 for p in parts if "when" not in p)
        slower = any(b.period and abs(b.period - min(x.period for x in self.blocks)) > 1e-12 for b in self.blocks)
        most = "at most " if slower else ""  # a slower block's frames go out every few ticks
        return f"{most}{n} frame{'s' if n != 1 else ''} a tick: {', then '.join(parts) or 'none'}"

    def summary(self) -> str:
        if self.client is not None:
            stats, exchange = self.client.stats, self.client.exchange_supported
        elif hasattr(self, "_last"):
            stats, exchange = self._last
        else:
            return self.describe() + ": not opened"
        return f"{self.describe()}: {self.frames_a_tick(exchange)}; {stats.summary()}"


class SerialDevice(Device):
    """A board streaming text lines on a serial port: serial_in blocks pick numbered fields."""

    def __init__(self, config: DeviceConfig, blocks: list[BoundBlock]):
        super().__init__(config, blocks)
        self.port = None
        self._buf = bytearray()
        self._latest: dict[int, float] = {}
        self._seen: dict[int, float] = {}
        self.lines = 0
        self.bad_lines = 0
        self.fields = sorted({int(b.params.field) for b in blocks})

    def open(self) -> None:
        from gflow.hardware.transport import open_transport
        self.port = open_transport(self.config.port, self.config.baud or SERIAL_DEFAULT_BAUD, timeout_s=0,
                                   name=self.name)
        if self.config.boot_wait_s:
            time.sleep(self.config.boot_wait_s)
        start = time.monotonic()
        self._seen = {f: start for f in self.fields}   # the timeouts count from the open
        wait = max(b.params.timeout for b in self.blocks)
        while time.monotonic() - start < wait:
            self._read()
            if all(f in self._latest for f in self.fields):
                break
            time.sleep(0.002)
        self._check(time.monotonic(), first=True)

    def _read(self) -> None:
        import serial
        got = 0
        while True:  # everything that has arrived (the port does not block: timeout 0)
            try:
                data = self.port.read(READ_CHUNK)
            except (serial.SerialException, OSError) as exc:
                raise HardwareError(f"lost the link on '{self.config.port}' while reading lines: {exc}",
                                    device=self.name, code=E_PORT_LOST) from exc
            self._buf += data
            got += len(data)
            if len(data) < READ_CHUNK:
                break
        if not got:
            return
        if len(self._buf) > MAX_LINE_BUFFER:  # no newline for that long: not a line, keep the end
            del self._buf[:-READ_CHUNK]
            self.bad_lines += 1
        now = time.monotonic()
        while True:
            end = self._buf.find(b"\n")
            if end < 0:
                break
            line = bytes(self._buf[:end]).decode("ascii", "replace").strip()
            del self._buf[:end + 1]
            if line:
                self._parse(line, now)

    def _parse(self, line: str, now: float) -> None:
        self.lines += 1
        tokens = SERIAL_FIELD_RE.split(line)
        good = False
        for f in self.fields:
            if f < len(tokens):
                text = re.split(r"[:=]", tokens[f])[-1]
                try:
                    value = float(text)
                except ValueError:
                    continue
                if math.isfinite(value):
                    self._latest[f] = value
                    self._seen[f] = now
                    good = True
        if not good:
            self.bad_lines += 1

    def _check(self, now: float, first: bool = False) -> None:
        for b in self.blocks:
            f = int(b.params.field)
            if now - self._seen[f] > b.params.timeout or f not in self._latest:
                said = "no line" if first else "no new line"
                raise DeviceTimeout(f"{said} with field {f} (for serial_in '{b.name}') came from '{self.config.port}' "
                                    f"for {b.params.timeout:g} s ({self.lines} lines, {self.bad_lines} without the "
                                    f"fields read): is the board streaming, at {self.config.baud or SERIAL_DEFAULT_BAUD} "
                                    f"baud?", device=self.name)

    def before_hit(self, Z, t: float) -> None:
        self._read()
        self._check(time.monotonic())
        for b in self.blocks:
            b.params.values[0] = self._latest[int(b.params.field)]

    def close(self) -> None:
        if self.port is not None:
            self.port.close()
            self.port = None

    def describe(self) -> str:
        return f"device '{self.name}' (text lines on {self.config.port})"

    def summary(self) -> str:
        return f"{self.describe()}: {self.lines} lines, {self.bad_lines} without the fields read"


DEVICE_CLASSES = {"linx": LinxDevice, "serial": SerialDevice}


@dataclass
class Binding:
    """The devices of a run and the parameters that bind the hardware blocks to them."""

    devices: list[Device] = field(default_factory=list)
    params: dict[int, Params] = field(default_factory=dict)
    blocks: list[BoundBlock] = field(default_factory=list)

    def attach(self, system) -> None:
        self.system = system

    @property
    def outputs(self) -> list[BoundBlock]:
        return [b for b in self.blocks if b.z is not None]


def bind(checked, plan, urls: dict[str, str] | None = None) -> Binding:
    """Bind every hardware block of a checked (target hardware) diagram to its device.

    The diagram must have passed gflow.hardware_check.check_hardware: devices exist and
    their entries are valid. Returns the devices (not opened yet) and the parameter
    overrides to compile the plan with (compile_plan(plan, params=binding.params)).
    """
    urls = urls or {}
    entries = collect_entries(checked.diagram, checked.target)
    by_device: dict[str, list[BoundBlock]] = {}
    binding = Binding()
    for i, atom in enumerate(checked.atoms):
        info = atom.info
        if not getattr(info.block, "hardware", False):
            continue
        p = _bound_params(info.params)
        z = plan.z_slices[i][0] if i in plan.z_slices else None
        period, offset = info.timing if isinstance(info.timing, tuple) else (0.0, 0.0)
        b = BoundBlock(i, info.name, info.block.type_name, p, z, period=period, offset=offset)
        binding.params[i] = p
        binding.blocks.append(b)
        by_device.setdefault(p.device, []).append(b)
    for name, blocks in by_device.items():
        entry, pos = entries[name]
        cfg, problems = parse_device(name, entry, pos, urls.get(name))
        if problems:
            raise HardwareError(f"device '{name}': {problems[0][1]}", device=name, code="E441")
        binding.devices.append(DEVICE_CLASSES[cfg.protocol](cfg, blocks))
    return binding
