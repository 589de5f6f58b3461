"""A board streaming text lines on a serial port (e.g. Serial.println): its line-field inputs read each tick."""

from __future__ import annotations

import math
import re
import time

from gflow.errors import DeviceTimeout, HardwareError
from gflow.hardware.device_config import DeviceConfig
from gflow.hardware.io import BoundIO, Device
from gflow.hardware.transport import E_PORT_LOST

SERIAL_DEFAULT_BAUD = 9600
SERIAL_FIELD_RE = re.compile(r"[,;\s]+")
READ_CHUNK = 4096
MAX_LINE_BUFFER = 65536


class SerialDevice(Device):
    """A board streaming text lines on a serial port: its line-field inputs pick numbered fields."""

    def __init__(self, config: DeviceConfig, blocks: list[BoundIO]):
        super().__init__(config, blocks)
        self.port = None
        self._buf = bytearray()
        self._latest: dict[int, float] = {}
        self._seen: dict[int, float] = {}
        self.lines = 0
        self.bad_lines = 0
        self.fields = sorted({b.decl.channels[0] for b in blocks})

    def open(self) -> None:
        from gflow.hardware.transport import open_transport
        self.port = open_transport(self.config.port, self.config.baud or SERIAL_DEFAULT_BAUD, timeout_s=0,
                                   name=self.name)
        if self.config.boot_wait_s:
            time.sleep(self.config.boot_wait_s)
        start = time.monotonic()
        self._seen = {f: start for f in self.fields}   # the timeouts count from the open
        wait = max(b.decl.timeout_s for b in self.blocks)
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
            f, timeout = b.decl.channels[0], b.decl.timeout_s
            if now - self._seen[f] > timeout or f not in self._latest:
                said = "no line" if first else "no new line"
                raise DeviceTimeout(f"{said} with field {f} (for {b.type_name} '{b.name}') came from '{self.config.port}' "
                                    f"for {timeout:g} s ({self.lines} lines, {self.bad_lines} without the "
                                    f"fields read): is the board streaming, at {self.config.baud or SERIAL_DEFAULT_BAUD} "
                                    f"baud?", device=self.name)

    def before_hit(self, Z, t: float) -> None:
        self._read()
        self._check(time.monotonic())
        for b in self.blocks:
            if b.due(t):
                b.hand_in(Z, (self._latest[b.decl.channels[0]],))

    def close(self) -> None:
        if self.port is not None:
            self.port.close()
            self.port = None

    def describe(self) -> str:
        return f"device '{self.name}' (text lines on {self.config.port})"

    def summary(self) -> str:
        return f"{self.describe()}: {self.lines} lines, {self.bad_lines} without the fields read"
