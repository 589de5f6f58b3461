"""The LINX device client: a session with one board, opened the way LabVIEW opens it, with checked, timed and retried requests."""

from __future__ import annotations

import time
import warnings
from typing import Mapping, Sequence

from gflow.errors import DeviceTimeout, HardwareError, LinxStatusError, did_you_mean
from gflow.hardware import linx
from gflow.hardware.link import DEFAULT_RETRIES, FRAME_GAP_S, RETRY_GAP_S, LinxLink
from gflow.hardware.linkstats import DeviceInfo, LinkStats
from gflow.hardware.transport import DEFAULT_TIMEOUT_S, is_virtual, open_transport, usb_latency_s

__all__ = ["LinxClient", "LinkStats", "DeviceInfo", "RETRY_GAP_S"]

BOOT_WAIT_S = 2.0           # a real Nano resets when its port opens (DTR); its bootloader runs this long
SET_BAUD_SETTLE_S = 1.1     # the firmware answers set-baud ~1 s after switching
COUNT_DIVISORS = (1023, 1024)   # counts -> volts: LabVIEW's choice is unconfirmed, so the caller picks
E_NOT_A_CHANNEL = "E406"
CUSTOM_COMMAND_MODES = (True, False, "force")
OPEN_FALLBACK_BAUDS = (115200,)  # where a session that ended without a disconnect may have left a board
PROBE_TIMEOUT_S = 0.1


class LinxClient(LinxLink):
    """One LINX session over an open transport. Use LinxClient.open(url) to get one.

    Every request gets a fresh packet number; the answer must echo it (answers to earlier
    attempts are discarded as stale). A request is tried 1 + retries times. A rejected answer
    (bad checksum, a frame cut short, a wrong packet number, status 2) is resent at once; only
    silence waits out timeout_s. A board that never answers ends in DeviceTimeout, a port that
    vanishes in HardwareError, a non-zero status in LinxStatusError: never a hang.

    custom_command: True (the default) uses gflow's 0xFC00 exchange when the board's device name
    says it runs gflow's firmware; False never; "force" always, unasked (a board whose own
    firmware implements gflow's 0xFC00 without saying so). A stock LINX board restarts on a
    custom command it has not registered, so the default never sends one to it.
    """

    def __init__(self, port, *, url: str | None = None, name: str = "nano", timeout_s: float = DEFAULT_TIMEOUT_S,
                 retries: int = DEFAULT_RETRIES, custom_command: bool | str = True, frame_gap_s: float = FRAME_GAP_S):
        if custom_command not in CUSTOM_COMMAND_MODES or (isinstance(custom_command, int)
                                                          and not isinstance(custom_command, bool)):
            raise ValueError(f"custom_command must be True, False or 'force', got {custom_command!r}")
        super().__init__(port, url=url, name=name, timeout_s=timeout_s, retries=retries, frame_gap_s=frame_gap_s)
        self.custom_command = custom_command
        self.close_error: HardwareError | None = None
        self.gflow_version: int | None = None
        self._session = False
        self._exchange: bool | None = True if custom_command == "force" else (None if custom_command else False)
        self._channels: dict[str, tuple[int, ...]] = {}
        self._ai_reference_uv: int | None = None
        self._info: dict = {}

    # --- opening ------------------------------------------------------------------------------
    @classmethod
    def open(cls, url: str, baud: int = linx.DEFAULT_BAUD, *, boot_wait_s: float | None = None,
             negotiate_baud: bool | int = True, timeout_s: float = DEFAULT_TIMEOUT_S,
             retries: int = DEFAULT_RETRIES, name: str = "nano", custom_command: bool | str = True,
             frame_gap_s: float | None = None) -> "LinxClient":
        """Open the port and the session as LabVIEW does (shared/LINX.md "Opening a session").

        baud: the rate to open at (a LINX listener starts at 9600). boot_wait_s: seconds to wait
        after opening before the first frame; None waits BOOT_WAIT_S for a device path and
        nothing for a URL or a pty (neither resets on open). negotiate_baud: True switches to
        the board's max baud, False stays at `baud`, an int switches to that rate.
        custom_command: see the class. frame_gap_s: how late the rest of a begun answer may come
        before it counts as cut short and is asked for again; None: FRAME_GAP_S plus the USB
        adapter's latency timer where the driver tells it (an FTDI chip holds bytes that long).
        """
        if frame_gap_s is None:
            frame_gap_s = FRAME_GAP_S + usb_latency_s(url)
        port = open_transport(url, baud, timeout_s, name)
        client = cls(port, url=url, name=name, timeout_s=timeout_s, retries=retries, custom_command=custom_command,
                     frame_gap_s=frame_gap_s)
        if boot_wait_s is None:
            boot_wait_s = 0.0 if is_virtual(url) else BOOT_WAIT_S
        try:
            client._start_session(boot_wait_s, negotiate_baud)
        except BaseException:
            port.close()
            client._port = None
            raise
        return client

    def _start_session(self, boot_wait_s: float, negotiate_baud: bool | int) -> None:
        if boot_wait_s > 0:
            time.sleep(boot_wait_s)
        self._flush_input()
        self._first_sync()
        self._info["api_version"] = self.api_version()
        self._info["max_baud"] = self.max_baud()
        if negotiate_baud is not False and negotiate_baud is not None:
            target = self._info["max_baud"] if negotiate_baud is True else int(negotiate_baud)
            if target > self._info["max_baud"]:
                raise HardwareError(f"baud override {target} exceeds the board's maximum {self._info['max_baud']}",
                                    device=self.name)
            if target != self.baud:
                self.set_baud(target)
        self._info["device_id"] = self.device_id()
        self._identify(self.device_name())
        self._ai_reference_uv = self.ai_reference_uv()
        for kind in ("dio", "ai", "ao", "pwm"):
            self._channels[kind] = tuple(self.channels(kind))
        self._session = True

    def _first_sync(self) -> None:
        """Sync at the opening rate; if nothing answers, also at the rates a session that ended
        without a disconnect (a stock board, a crashed host) may have left a board at that did
        not reset when its port opened."""
        opened = self.baud
        try:
            self.sync()
            return
        except DeviceTimeout as exc:
            first = exc
        tried = [opened]
        for rate in OPEN_FALLBACK_BAUDS:
            if rate in tried:
                continue
            tried.append(rate)
            time.sleep(RETRY_GAP_S)         # what the board made of our frames at the wrong rate times out
            self._switch_host_baud(rate)
            try:
                self.request(linx.CMD_SYNC, timeout_s=PROBE_TIMEOUT_S, retries=0)
                return
            except DeviceTimeout:
                pass
        self._switch_host_baud(opened)
        raise DeviceTimeout(f"no LINX board answers on '{self.url}' at {' or '.join(map(str, tried))} baud "
                            f"({1 + self.retries} syncs of {self.timeout_s:g} s): check that LINX or gflow firmware "
                            f"is flashed, the port and baud are right, and the board has booted (boot_wait_s)",
                            device=self.name) from first

    def _switch_host_baud(self, rate: int) -> None:
        import serial
        try:
            self._port.baudrate = rate
        except (serial.SerialException, OSError, ValueError) as exc:
            raise self._lost_link(f"switching the host port to {rate} baud", exc) from exc
        self.baud = rate
        self._reader.clear()

    def _identify(self, name: str) -> None:
        """Which firmware the board runs, from its name; whether 0xFC00 is used follows from it."""
        self._info["name"] = name
        self.gflow_version = linx.gflow_firmware_version(name)
        if self.custom_command is True:
            self._exchange = self.gflow_version is not None

    @property
    def firmware(self) -> str:
        """'gflow N' when the board's name announces gflow's firmware, else 'stock LINX'."""
        return f"gflow {self.gflow_version}" if self.gflow_version is not None else "stock LINX"

    @property
    def info(self) -> DeviceInfo:
        return DeviceInfo(self.url, self._info.get("device_id", (0, 0)), self._info.get("api_version", (0, 0, 0)),
                          self._info.get("name", ""), self._info.get("max_baud", 0), self.baud,
                          self._ai_reference_uv or 0, dict(self._channels), self._exchange, self.firmware)

    @property
    def exchange_supported(self) -> bool | None:
        """Whether exchange() uses gflow's 0xFC00 (decided when the session opened; None before)."""
        return self._exchange

    # --- system commands ----------------------------------------------------------------------
    def sync(self) -> None:
        self.request(linx.CMD_SYNC)

    def device_id(self) -> tuple[int, int]:
        """(family, id): (2, 5) for an Arduino Nano."""
        return linx.decode_device_id(self.request(linx.CMD_GET_DEVICE_ID).data, device=self.name)

    def api_version(self) -> tuple[int, int, int]:
        return linx.decode_api_version(self.request(linx.CMD_GET_API_VERSION).data, device=self.name)

    def max_baud(self) -> int:
        return linx.decode_u32(self.request(linx.CMD_GET_MAX_BAUD).data, what="get max baud", device=self.name)

    def device_name(self) -> str:
        return linx.decode_device_name(self.request(linx.CMD_GET_DEVICE_NAME).data)

    def ai_reference_uv(self) -> int:
        return linx.decode_u32(self.request(linx.CMD_GET_AI_REFERENCE).data, what="get AI reference",
                               device=self.name)

    def channels(self, kind: str) -> list[int]:
        """The board's channel list of one kind: dio, ai, ao, pwm, qe, uart, i2c, spi, can."""
        cmd = linx.CHANNEL_LIST_COMMANDS.get(kind)
        if cmd is None:
            hint = did_you_mean(kind, linx.CHANNEL_LIST_COMMANDS)
            raise ValueError(f"unknown channel kind {kind!r}; known: {', '.join(linx.CHANNEL_LIST_COMMANDS)}"
                             + (f" ({hint})" if hint else ""))
        return list(self.request(cmd).data)

    def set_baud(self, baud: int) -> None:
        """Switch board and host to `baud`: send, drain, switch, await the answer at the new rate, sync."""
        import serial
        with self._lock:
            self._check_open()
            old = self.baud
            packet = self._next_packet()
            self._write(linx.build_command(packet, linx.CMD_SET_BAUD, linx.encode_u32(baud)), linx.CMD_SET_BAUD)
            try:
                self._port.flush()
                self._port.baudrate = baud
            except (serial.SerialException, OSError, ValueError) as exc:
                raise self._lost_link(f"switching the host port to {baud} baud", exc) from exc
            self.baud = baud
            problems: list[str] = []
            resp, _ = self._await(packet, self._last_write + SET_BAUD_SETTLE_S + self.timeout_s, linx.CMD_SET_BAUD,
                                  problems)
            self._sent.append(packet)
            if resp is None:
                self._recover_baud(baud, old, problems)
                return
            if resp.status != linx.STATUS_OK:
                raise LinxStatusError(f"set baud {baud} on '{self.url}' answered status "
                                      f"{linx.status_name(resp.status)}", resp.status, device=self.name)
            self.stats.frames += 1
        self.sync()

    def _recover_baud(self, baud: int, old: int, problems: list[str]) -> None:
        """The set-baud answer was lost: find the rate the board is at, or fail saying both tried."""
        last = problems[-1] if problems else "nothing came back"
        try:
            self.sync()         # the board switched and only its answer was lost
            return
        except DeviceTimeout:
            pass                # not at the new rate: try the old one below
        self._switch_host_baud(old)
        try:
            self.sync()
        except DeviceTimeout as exc:
            raise DeviceTimeout(f"set baud {baud} on '{self.url}': no answer at {baud} nor at {old} baud ({last})",
                                device=self.name) from exc
        warnings.warn(f"device '{self.name}': set baud {baud} was not answered ({last}); the link stays at "
                      f"{old} baud", RuntimeWarning, stacklevel=3)

    def disconnect(self) -> None:
        """Send LINX's disconnect: the board's listener restarts at 9600, and so does the host port.

        On stock LINX each restart leaks the listener's two 64-byte buffers (a Nano not reset in
        between goes silent after a few): close() sends it only to gflow's firmware."""
        with self._lock:
            try:
                self.request(linx.CMD_DISCONNECT, retries=0)
            finally:
                self._session = False
                if self._port is not None and not self._lost:
                    self._switch_host_baud(linx.DEFAULT_BAUD)

    def _leave_board(self) -> None:
        """End the session the way that is safe for the board's firmware.

        gflow's firmware: disconnect. Stock LINX: no disconnect (it would restart the listener,
        leaking RAM); where the session raised the rate, a set-baud back to 9600, which does not
        restart the listener and leaves the board where the next session (or LabVIEW) opens it.
        That costs the firmware's 1 s set-baud wait."""
        if self.gflow_version is not None:
            self.disconnect()
            return
        self._session = False
        if self.baud != linx.DEFAULT_BAUD:
            self.set_baud(linx.DEFAULT_BAUD)

    def close(self) -> None:
        """End the session (see _leave_board) if the board is still there, and close the port;
        safe to call twice."""
        if self._port is None:
            return
        try:
            if self._session and not self._lost:
                self._leave_board()
        except HardwareError as exc:
            self.close_error = exc      # the board is gone; closing the port is all that is left
        finally:
            self._session = False
            self._port.close()
            self._port = None

    def __enter__(self) -> "LinxClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- I/O ----------------------------------------------------------------------------------
    def _check_channels(self, kind: str, chans: Sequence[int], what: str) -> None:
        known = self._channels.get(kind)
        if known is None:
            return
        bad = [c for c in chans if c not in known]
        if bad:
            listed = ", ".join(map(str, known)) or "none"
            raise HardwareError(f"{what}: {', '.join(map(str, bad))} {'is' if len(bad) == 1 else 'are'} not "
                                f"{kind.upper()} channel{'s' if len(bad) != 1 else ''} of this board "
                                f"({kind.upper()} channels: {listed})", device=self.name, code=E_NOT_A_CHANNEL)

    def analog_read(self, channels: Sequence[int]) -> list[int]:
        """ADC counts of the channels, in order (10-bit on a Nano: 0..1023)."""
        channels = list(channels)
        self._check_channels("ai", channels, "analog read")
        resp = self.request(linx.CMD_ANALOG_READ, linx.encode_analog_read(channels))
        return linx.decode_analog_read(resp.data, len(channels), device=self.name)

    def counts_to_volts(self, counts: Sequence[int], *, divisor: int = 1023) -> list[float]:
        if divisor not in COUNT_DIVISORS:
            raise ValueError(f"divisor must be 1023 or 1024 (full-scale count or 2**bits), got {divisor}")
        if self._ai_reference_uv is None:
            self._ai_reference_uv = self.ai_reference_uv()
        scale = self._ai_reference_uv * 1e-6 / divisor
        return [c * scale for c in counts]

    def analog_read_volts(self, channels: Sequence[int], *, divisor: int = 1023) -> list[float]:
        """Volts = counts * AI reference / divisor; divisor 1023 or 1024, said explicitly."""
        return self.counts_to_volts(self.analog_read(channels), divisor=divisor)

    def _pwm_args(self, duties: Mapping[int, int] | None) -> tuple[list[int], list[int]]:
        duties = dict(duties or {})
        pins, values = list(duties), list(duties.values())
        for pin, duty in duties.items():
            if not isinstance(duty, int) or not 0 <= duty <= 255:
                raise ValueError(f"device '{self.name}': PWM duty for D{pin} must be an integer 0..255, got {duty!r}")
        self._check_channels("pwm", pins, "PWM set")
        return pins, values

    def pwm_set(self, duties: Mapping[int, int]) -> None:
        """Set several PWM duties (pin -> 0..255) in ONE frame, so they change together."""
        pins, values = self._pwm_args(duties)
        if pins:
            self.request(linx.CMD_PWM_SET_DUTY, linx.encode_pwm_duty(pins, values))

    def digital_write(self, levels: Mapping[int, int]) -> None:
        """Set digital pins (pin -> 0/1) in one frame; the pins become outputs (on a PWM pin
        this also ends its PWM, as Arduino's digitalWrite does)."""
        pins = list(levels)
        self._check_channels("dio", pins, "digital write")
        self.request(linx.CMD_DIGITAL_WRITE, linx.encode_digital_write(pins, [int(bool(v)) for v in levels.values()]))

    def safe_zero(self, pins: Sequence[int]) -> str:
        """Drive the PWM pins to 0: a PWM set of duty 0 in one frame, or, where the board
        refuses that (a status other than 0), the pins written LOW by digital write (0x0041),
        which stock LINX always takes. Returns 'pwm' or 'digital' (the way that worked); a
        failed digital write raises as any request does."""
        pins = list(pins)
        if not pins:
            return "pwm"
        try:
            self.pwm_set({pin: 0 for pin in pins})
            return "pwm"
        except LinxStatusError:
            pass            # refused; the digital write below does not depend on the PWM path
        self.digital_write({pin: 0 for pin in pins})
        return "digital"

    def digital_read(self, pins: Sequence[int]) -> list[int]:
        pins = list(pins)
        self._check_channels("dio", pins, "digital read")
        resp = self.request(linx.CMD_DIGITAL_READ, linx.encode_digital_read(pins))
        return linx.decode_digital_read(resp.data, len(pins), device=self.name)

    def exchange(self, ai_channels: Sequence[int], pwm: Mapping[int, int] | None = None) -> list[int]:
        """One control cycle: set the PWM duties, then read the analog channels -> counts.

        One 0xFC00 round trip when the session uses gflow's command (exchange_supported: the
        board's name says gflow's firmware, or custom_command="force"), else a PWM set followed
        by an analog read, in that order.
        """
        channels = list(ai_channels)
        pins, duties = self._pwm_args(pwm)
        if self._exchange:
            self._check_channels("ai", channels, "exchange")
            try:
                resp = self.request(linx.CMD_GFLOW_EXCHANGE, linx.encode_exchange(channels, pins, duties))
            except LinxStatusError as exc:
                if exc.status != linx.STATUS_NOT_SUPPORTED:
                    raise
                self._exchange = False      # forced, and the firmware says it has no such command
            else:
                return linx.decode_analog_read(resp.data, len(channels), device=self.name, what="exchange")
        if pins:
            self.request(linx.CMD_PWM_SET_DUTY, linx.encode_pwm_duty(pins, duties))
        return self.analog_read(channels) if channels else []
