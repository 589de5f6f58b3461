"""`gflow device serve` and `gflow device info`, through their argparse entry points."""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from gflow.commands import device
from gflow.hardware.client import LinxClient
from gflow.hardware.virtual_nano import VirtualNano

ROOT = Path(__file__).resolve().parents[2]
MAIN = ("import argparse, sys\n"
        "from gflow.commands import device\n"
        "p = argparse.ArgumentParser(prog='gflow')\n"
        "device.register(p.add_subparsers(dest='command', required=True))\n"
        "a = p.parse_args(sys.argv[1:])\n"
        "sys.exit(a.func(a))\n")


def parse(*argv):
    p = argparse.ArgumentParser(prog="gflow")
    device.register(p.add_subparsers(dest="command", required=True))
    return p.parse_args(argv)


@pytest.mark.parametrize("listen", ["pty", "tcp://127.0.0.1:0"])
def test_serve_prints_where_to_connect_and_stops_cleanly_on_ctrl_c(listen):
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.Popen([sys.executable, "-c", MAIN, "device", "serve", "--listen", listen, "--baud", "115200",
                             "--latency-ms", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        url = proc.stdout.readline().strip()
        assert url.startswith("/dev/pts/" if listen == "pty" else "socket://127.0.0.1:"), url
        with LinxClient.open(url, 115200, negotiate_baud=False, timeout_s=0.5) as nano:
            assert nano.device_name() == "Arduino Nano 328"
            assert 0 <= nano.analog_read([0])[0] <= 1023
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=5) == 0
        err = proc.stderr.read()
        assert "virtual Nano on" in err and "frames answered" in err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_serve_refuses_what_it_cannot_do(capsys):
    assert device.run(parse("device", "serve", "--plant", "diagrams/beam.yaml")) == 2
    assert "--plant diagrams/beam.yaml" in capsys.readouterr().err
    assert device.run(parse("device", "serve", "--fault", "drop=7")) == 2
    assert "drop takes a probability" in capsys.readouterr().err
    assert device.run(parse("device", "serve", "--baud", "12345")) == 2
    assert device.run(parse("device", "serve", "--listen", "udp://x")) == 2
    assert "--listen udp://x" in capsys.readouterr().err
    assert device.run(parse("device", "serve", "--no-custom-command", "--firmware", "gflow")) == 2
    assert "contradicts --firmware gflow" in capsys.readouterr().err
    assert device.run(parse("device", "info", "socket://127.0.0.1:9", "--baud", "0")) == 2
    assert "--baud 0" in capsys.readouterr().err


def test_info_prints_what_the_board_reports(capsys):
    with VirtualNano(listen="tcp://127.0.0.1:0", baud=9600, latency_ms=0.0) as board:
        assert device.run(parse("device", "info", board.url, "--no-negotiate")) == 0
    out = capsys.readouterr().out
    rows = dict(re.split(r"\s{2,}", line, maxsplit=1) for line in out.splitlines())
    assert rows["name"] == "Arduino Nano 328 (gflow 1)" and rows["firmware"] == "gflow 1"
    assert rows["device id"] == "family 0x02, id 0x05 (Arduino Nano)"
    assert rows["LINX API"] == "3.0.0"
    assert rows["AI reference"] == "5 V (5000000 uV)"
    assert rows["baud"].startswith("9600 (board maximum 115200")
    assert (rows["DIO channels"], rows["AI channels"], rows["AO channels"]) == ("0-13", "0-7", "none")
    assert rows["PWM channels"] == "3, 5, 6, 9-11"
    assert rows["gflow 0xFC00"].startswith("supported")


def test_info_on_a_missing_port_names_it(capsys):
    assert device.run(parse("device", "info", "/dev/ttyGFLOW_NOPE")) == 1
    assert "/dev/ttyGFLOW_NOPE" in capsys.readouterr().err


def test_channel_ranges_are_compact():
    assert device._ranges([]) == "none"
    assert device._ranges(range(14)) == "0-13"
    assert device._ranges([3, 5, 6, 9, 10, 11]) == "3, 5, 6, 9-11"
    assert device._ranges([0]) == "0"
