"""Transports: a serial link opened by device path or pyserial URL, with failures named by port."""

from __future__ import annotations

import errno
import importlib
import os
import re

from gflow.errors import HardwareError

DEFAULT_TIMEOUT_S = 0.5

E_PORT_MISSING = "E401"
E_PORT_BUSY = "E402"
E_PORT_DENIED = "E403"
E_BAD_URL = "E404"
E_PORT_LOST = "E405"

_SCHEME = re.compile(r"^([A-Za-z][A-Za-z0-9_+.-]*)://")
_HANDLER_PACKAGE = "serial.urlhandler"


def url_scheme(url_or_path: str) -> str | None:
    """'socket' for 'socket://host:port'; None for a device path."""
    m = _SCHEME.match(url_or_path)
    return m.group(1).lower() if m else None


def is_virtual(url_or_path: str) -> bool:
    """True for a URL or a pseudo-terminal: nothing there resets on open like a real Nano."""
    return url_scheme(url_or_path) is not None or url_or_path.startswith("/dev/pts/")


def known_schemes() -> list[str]:
    """URL schemes pyserial ships handlers for (their modules may still fail to import)."""
    import serial.urlhandler as handlers
    folder = os.path.dirname(handlers.__file__)
    return sorted(name[len("protocol_"):-3] for name in os.listdir(folder)
                  if name.startswith("protocol_") and name.endswith(".py"))


def _check_scheme(scheme: str, url: str, name: str | None) -> None:
    """Import the scheme's handler ourselves, so a missing dependency is reported as such.

    pyserial's serial_for_url turns every ImportError into "protocol not known", which hides
    e.g. cp2110:// needing the `hid` module; this tells the two apart.
    """
    module = f"{_HANDLER_PACKAGE}.protocol_{scheme}"
    try:
        importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name != module:
            raise HardwareError(f"cannot open '{url}': the {scheme}:// handler needs the Python module "
                                f"'{exc.name}', which is not installed", device=name, code=E_BAD_URL) from exc
        raise HardwareError(f"cannot open '{url}': unknown URL scheme '{scheme}://' (pyserial knows: "
                            f"{', '.join(s + '://' for s in known_schemes())}; or give a device path such as "
                            f"/dev/ttyUSB0)", device=name, code=E_BAD_URL) from exc
    except ImportError as exc:
        raise HardwareError(f"cannot open '{url}': the {scheme}:// handler failed to import: {exc}",
                            device=name, code=E_BAD_URL) from exc


def usb_latency_s(path: str, sysfs: str = "/sys/bus/usb-serial/devices") -> float:
    """How long the USB adapter behind a device path may hold received bytes: its latency
    timer where the driver exposes one (FTDI's ftdi_sio: latency_timer, 16 ms by default), else
    0. Follows links such as /dev/serial/by-id/...; 0 for URLs and ptys."""
    if url_scheme(path) is not None:
        return 0.0
    name = os.path.basename(os.path.realpath(path))
    try:
        with open(os.path.join(sysfs, name, "latency_timer")) as f:
            return int(f.read().strip()) / 1000.0
    except (OSError, ValueError):
        return 0.0


def available_ports() -> list[str]:
    from serial.tools import list_ports
    return sorted(p.device for p in list_ports.comports())


def _open_error(url: str, exc: Exception, name: str | None) -> HardwareError:
    err = getattr(exc, "errno", None)
    if err in (errno.ENOENT, errno.ENODEV, errno.ENXIO):
        ports = available_ports()
        hint = f"available ports: {', '.join(ports)}" if ports else "no serial ports found: is the board plugged in?"
        return HardwareError(f"cannot open port '{url}': no such device ({hint})", device=name, code=E_PORT_MISSING)
    if err in (errno.EBUSY, errno.EAGAIN, errno.EWOULDBLOCK) or "exclusively lock" in str(exc):
        return HardwareError(f"cannot open port '{url}': it is busy (another program has it open: close the "
                             f"Arduino IDE serial monitor or the other gflow run)", device=name, code=E_PORT_BUSY)
    if err in (errno.EACCES, errno.EPERM):
        return HardwareError(f"cannot open port '{url}': permission denied (on Linux add yourself to the "
                             f"'dialout' group and log in again)", device=name, code=E_PORT_DENIED)
    if err == errno.ECONNREFUSED or "Connection refused" in str(exc):
        return HardwareError(f"cannot open '{url}': connection refused (is `gflow device serve` running "
                             f"there?)", device=name, code=E_PORT_MISSING)
    return HardwareError(f"cannot open '{url}': {exc}", device=name, code=E_PORT_MISSING)


def open_transport(url_or_path: str, baud: int = 9600, timeout_s: float = DEFAULT_TIMEOUT_S,
                   name: str | None = None, *, write_timeout_s: float | None = None):
    """Open a serial port or pyserial URL (socket://, loop://, spy://, rfc2217://, ...), 8N1.

    Returns the pyserial object (read/write/flush/baudrate/in_waiting/close). Device paths
    are opened for exclusive use, so a second gflow on the same port is refused as busy.
    A missing, busy or forbidden port raises HardwareError naming it.
    """
    import serial

    if not isinstance(url_or_path, str) or not url_or_path:
        raise HardwareError(f"no port given (expected a device path or URL, got {url_or_path!r})",
                            device=name, code=E_BAD_URL)
    if not isinstance(baud, int) or baud <= 0:
        raise HardwareError(f"baud rate must be a positive integer, got {baud!r}", device=name, code=E_BAD_URL)
    scheme = url_scheme(url_or_path)
    kwargs = dict(baudrate=baud, bytesize=8, parity="N", stopbits=1, timeout=timeout_s,
                  write_timeout=timeout_s if write_timeout_s is None else write_timeout_s)
    if scheme is not None:
        _check_scheme(scheme, url_or_path, name)
    elif os.name == "posix":
        kwargs["exclusive"] = True
    try:
        port = serial.serial_for_url(url_or_path, **kwargs)
    except (serial.SerialException, OSError, ValueError) as exc:
        raise _open_error(url_or_path, exc, name) from exc
    sock = getattr(port, "_socket", None)
    if sock is not None:
        # a serial line sends each byte at once; Nagle would hold a small write back until
        # the previous one is acknowledged
        import socket
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return port
