"""A diagram's `devices:` entries: collected over its subsystems, checked, and read into DeviceConfig."""

from __future__ import annotations

from dataclasses import dataclass

from gflow.errors import NOWHERE, Pos
from gflow.hardware.nano_commands import MAX_BAUD, SUPPORTED_BAUDS
from gflow.iodecl import ANALOG_IN, DIGITAL_OUT, LINE_IN, PWM_OUT

PROTOCOLS = ("linx", "serial")
# the kinds of I/O a device of each protocol serves
PROTOCOL_KINDS = {"linx": (ANALOG_IN, PWM_OUT, DIGITAL_OUT), "serial": (LINE_IN,)}
DEVICE_KEYS = ("protocol", "port", "baud", "timeout", "retries", "boot_wait", "custom_command", "on_host_silent",
               "host_timeout", "doc")
ON_HOST_SILENT = ("keep", "stop")   # --target deployed: what the board does when the host falls silent
# the rates a Nano's LINX listener can be switched to (its UART's standard rates up to its max baud)
LINX_BAUDS = tuple(b for b in SUPPORTED_BAUDS if b <= MAX_BAUD)


def linx_baud_problem(baud) -> str | None:
    """Why a LINX board cannot take this baud (None: it can); the rates it takes are LINX_BAUDS."""
    if isinstance(baud, bool) or not isinstance(baud, int) or baud not in LINX_BAUDS:
        return (f"a Nano's LINX firmware takes {', '.join(map(str, LINX_BAUDS))} baud, not {baud!r}"
                + (f" (its maximum is {MAX_BAUD})" if isinstance(baud, (int, float)) and baud > MAX_BAUD else ""))
    return None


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
    on_host_silent: str = "keep"        # deployed: keep regulating, or stop (outputs 0), when the host is silent
    host_timeout_s: float = 0.5         # deployed: ... for this long
    pos: Pos = NOWHERE


def check_baud_override(baud, command: str = "gflow run") -> None:
    """--baud: UsageError (exit 2) naming the rate when a LINX board cannot take it."""
    problem = linx_baud_problem(baud)
    if problem:
        from gflow.errors import UsageError
        raise UsageError(f"{command}: --baud {baud}: the board cannot take it: {problem}\n"
                         "  fix: give one of those rates, e.g. --baud 115200")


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


def parse_device(name: str, entry: dict, pos: Pos, url: str | None = None, baud: int | None = None):
    """(DeviceConfig, [(pos, what, why, fix)]) of one `devices:` entry; url overrides its port, baud
    (--baud, checked by the caller) the baud of a LINX device."""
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
            ("boot_wait", "boot_wait_s", float, lambda v: v >= 0, "a number of seconds >= 0, e.g. 2.0"),
            ("host_timeout", "host_timeout_s", float, lambda v: 0.01 <= v <= 60, "seconds from 0.01 to 60, e.g. 0.5")):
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
    if baud is not None and cfg.protocol == "linx":
        cfg.baud = baud
    elif cfg.protocol == "linx" and cfg.baud is not None and linx_baud_problem(cfg.baud):
        problems.append((where("baud"), f"device '{name}': baud {cfg.baud} is not a rate the board takes",
                         linx_baud_problem(cfg.baud), "write baud: 115200 (or 9600 to stay at the opening rate), "
                         "or override it with --baud"))
    if "custom_command" in values:
        if isinstance(values["custom_command"], bool):
            cfg.custom_command = values["custom_command"]
        else:
            problems.append((where("custom_command"), f"device '{name}': custom_command must be true or false", "",
                             "write custom_command: false to never use gflow's 0xFC00"))
    if "on_host_silent" in values:
        if values["on_host_silent"] in ON_HOST_SILENT:
            cfg.on_host_silent = values["on_host_silent"]
        else:
            problems.append((where("on_host_silent"), f"device '{name}': on_host_silent must be keep or stop",
                             "--target deployed: the board keeps regulating, or stops with every output at 0, "
                             "when the host is silent for host_timeout seconds", "write on_host_silent: stop"))
    if cfg.port is None:
        problems.append((pos, f"device '{name}' has no port", "a hardware run opens the device's port",
                         f"add 'port: /dev/ttyUSB0' to the device, or run with --device {name}=URL"))
    return cfg, problems
