"""Transports: URLs and device paths open, and a missing, busy or unknown port is an error naming it."""

from __future__ import annotations

import os
import socket
import tty

import pytest

from gflow.errors import HardwareError
from gflow.hardware import transport
from gflow.hardware.transport import open_transport


def test_a_missing_device_is_named_with_the_ports_that_exist():
    with pytest.raises(HardwareError) as info:
        open_transport("/dev/ttyGFLOW_NOPE", 9600, name="nano")
    err = info.value
    assert err.code == transport.E_PORT_MISSING and err.device == "nano"
    assert "'/dev/ttyGFLOW_NOPE'" in str(err) and "no such device" in str(err)
    assert "ports" in str(err)


def test_a_port_already_open_is_reported_busy():
    master, slave = os.openpty()
    tty.setraw(slave)
    path = os.ttyname(slave)
    first = open_transport(path, 9600)
    try:
        with pytest.raises(HardwareError) as info:
            open_transport(path, 9600, name="nano")
        assert info.value.code == transport.E_PORT_BUSY and path in str(info.value)
    finally:
        first.close()
        os.close(master)
        os.close(slave)


def test_an_unknown_scheme_lists_the_known_ones():
    with pytest.raises(HardwareError) as info:
        open_transport("nosuch://x")
    assert info.value.code == transport.E_BAD_URL
    assert "unknown URL scheme 'nosuch://'" in str(info.value) and "socket://" in str(info.value)


def test_a_handler_missing_its_dependency_is_not_called_unknown(tmp_path, monkeypatch):
    import serial.urlhandler
    (tmp_path / "protocol_gflowfake.py").write_text("import gflow_no_such_dependency\n")
    monkeypatch.setattr(serial.urlhandler, "__path__", [*serial.urlhandler.__path__, str(tmp_path)])
    with pytest.raises(HardwareError) as info:
        open_transport("gflowfake://x")
    assert "needs the Python module 'gflow_no_such_dependency'" in str(info.value)


def test_socket_url_with_nothing_listening_is_refused():
    with socket.create_server(("127.0.0.1", 0)) as s:
        port = s.getsockname()[1]           # a port that was free a moment ago
    with pytest.raises(HardwareError) as info:
        open_transport(f"socket://127.0.0.1:{port}", timeout_s=0.2)
    assert "connection refused" in str(info.value) and str(port) in str(info.value)


def test_bad_arguments_are_hardware_errors():
    with pytest.raises(HardwareError, match="no port given"):
        open_transport("")
    with pytest.raises(HardwareError, match="positive integer"):
        open_transport("loop://", baud=0)


def test_url_classification():
    assert transport.url_scheme("socket://127.0.0.1:5555") == "socket"
    assert transport.url_scheme("/dev/ttyUSB0") is None
    assert transport.is_virtual("loop://") and transport.is_virtual("/dev/pts/4")
    assert not transport.is_virtual("/dev/ttyUSB0")
    assert {"socket", "loop", "spy"} <= set(transport.known_schemes())


def test_spy_url_wraps_a_port_and_logs_the_bytes(tmp_path):
    master, slave = os.openpty()
    tty.setraw(slave)
    log = tmp_path / "spy.txt"
    port = open_transport(f"spy://{os.ttyname(slave)}?file={log}", 115200, timeout_s=0.2)
    try:
        port.write(b"\xff\x07\x00\x01\x00\x00\x07")
        assert os.read(master, 64) == b"\xff\x07\x00\x01\x00\x00\x07"
    finally:
        port.close()
        os.close(master)
        os.close(slave)
    assert "ff 07 00 01" in log.read_text().lower()


def test_the_usb_latency_timer_is_read_where_the_driver_has_one(tmp_path):
    from gflow.hardware.transport import usb_latency_s
    (tmp_path / "ttyUSB0").mkdir()
    (tmp_path / "ttyUSB0" / "latency_timer").write_text("16\n")
    assert usb_latency_s("/dev/ttyUSB0", str(tmp_path)) == 0.016
    assert usb_latency_s("/dev/ttyUSB1", str(tmp_path)) == 0.0          # no such adapter (a CH340: no timer)
    assert usb_latency_s("socket://127.0.0.1:5555", str(tmp_path)) == 0.0
