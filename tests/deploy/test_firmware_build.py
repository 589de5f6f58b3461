"""The deployed image built for the Nano: it fits, it is cached, the size check fails over the
limits, and avrdude's command line is printed and run where avrdude exists."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent / "fixtures"))
import deployed_sim as ds  # noqa: E402

from gflow.deploy import image as image_mod  # noqa: E402

pytestmark = pytest.mark.avr


@pytest.fixture(scope="module")
def echo():
    ds.require_avr()
    return ds.echo_image()


def test_the_echo_image_builds_and_fits(echo):
    assert echo.elf.exists() and echo.hex.exists()
    assert echo.flash_limit == 30720 and echo.ram_limit == 2048 - 512
    assert 0 < echo.flash <= echo.flash_limit and 0 < echo.ram <= echo.ram_limit
    text = (ds.ECHO / "model.h").read_bytes() + (ds.ECHO / "model.c").read_bytes()
    assert echo.model_id == hashlib.sha256(text).hexdigest()[:8]
    # the figures avr-size gives for the ELF's sections
    sizes = subprocess.run(["avr-size", "-A", str(echo.elf)], capture_output=True, text=True, check=True).stdout
    sections = {p[0]: int(p[1]) for p in (ln.split() for ln in sizes.splitlines()) if len(p) >= 2 and p[1].isdigit()}
    assert echo.flash == sections[".text"] + sections[".data"]
    assert echo.ram == sections[".data"] + sections[".bss"] + sections.get(".noinit", 0)


def test_a_second_build_compiles_nothing(echo):
    mtime = echo.hex.stat().st_mtime_ns
    again = ds.echo_image()
    assert not again.built and again.hex == echo.hex and again.hex.stat().st_mtime_ns == mtime


def test_another_model_is_another_image(echo):
    other = ds.echo_image(rate_hz=500)
    assert other.model_id != echo.model_id and other.hex != echo.hex


def _make(echo, tmp_path, *extra) -> subprocess.CompletedProcess:
    core = image_mod.cache_root() / "avr"
    return subprocess.run(["make", "-C", str(image_mod.FIRMWARE_DIR), "deployed", f"MODEL_DIR={ds.ECHO}",
                           f"DEPLOY_OUT={tmp_path / 'out'}", f"BUILD={core}", *extra],
                          capture_output=True, text=True, timeout=600)


@pytest.mark.parametrize("limit, message", [("FLASH_LIMIT=4000", "error: flash use exceeds 4000 bytes"),
                                            ("STACK_MARGIN=1948", "error: static RAM use exceeds 100 bytes")])
def test_the_size_check_fails_over_the_limits(echo, tmp_path, limit, message):
    proc = _make(echo, tmp_path, limit)
    assert proc.returncode != 0
    assert message in proc.stdout


def test_make_names_a_missing_model(echo, tmp_path):
    proc = subprocess.run(["make", "-C", str(image_mod.FIRMWARE_DIR), "deployed", f"MODEL_DIR={tmp_path}",
                           f"DEPLOY_OUT={tmp_path / 'out'}"], capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0
    assert "must name a folder holding model.h and model.c" in proc.stdout


def test_a_model_that_does_not_compile_is_an_image_error(tmp_path):
    ds.require_avr()
    with pytest.raises(image_mod.ImageError, match="building the deployed image failed"):
        image_mod.build((ds.ECHO / "model.h").read_text(), "this is not C;\n", cache=None)


def test_the_maglev_model_fits():
    ds.require_avr()
    from gflow.deploy.emit import deploy
    model = deploy(str(ds.REPO / "diagrams" / "maglev_pid_deployed.yaml"))
    img = image_mod.build(model.header, model.c_source)
    assert img.flash <= img.flash_limit and img.ram <= img.ram_limit
    assert img.model_id == image_mod.model_id(model.header, model.c_source)


def test_avrdude_is_printed_and_run_where_it_exists(echo, tmp_path, monkeypatch, capsys):
    expected = ["avrdude", "-p", "atmega328p", "-c", "arduino", "-P", "/dev/ttyUSB7", "-b", "115200", "-D",
                "-U", f"flash:w:{echo.hex}:i"]
    assert image_mod.flash_command(echo, "/dev/ttyUSB7") == expected
    # without avrdude: printed, not run
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    assert image_mod.flash(echo, "/dev/ttyUSB7", out=sys.stdout) is False
    out = capsys.readouterr().out
    assert " ".join(expected) in out and "avrdude is not installed" in out
    # with an avrdude on PATH (a script that records its arguments): printed and run
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    record = tmp_path / "args.txt"
    script = bin_dir / "avrdude"
    script.write_text(f"#!/bin/sh\nprintf '%s\\n' \"$@\" > {record}\n")
    script.chmod(0o755)
    monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}/usr/bin:/bin")
    assert image_mod.flash(echo, "/dev/ttyUSB7", out=sys.stdout) is True
    assert record.read_text().split("\n")[:-1] == expected[1:]
    # a failing avrdude: an ImageError with its output and the old bootloader's rate as the fix
    script.write_text("#!/bin/sh\necho 'stk500_recv(): programmer is not responding' >&2\nexit 1\n")
    with pytest.raises(image_mod.ImageError, match="not responding"):
        image_mod.flash(echo, "/dev/ttyUSB7", out=sys.stdout)
