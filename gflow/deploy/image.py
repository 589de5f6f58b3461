"""The deployed image: a model's C (model.h, model.c) built into firmware/gflow_deployed for the
Nano with `make -C firmware deployed`, cached, and flashed with avrdude.

    image = build(header_text, source_text)      # or build_dir(Path("tests/deploy/fixtures/echo"))
    image.elf, image.hex, image.flash, image.ram  # the size line make printed, read back
    flash(image, "/dev/ttyUSB0")                  # prints the avrdude command line and runs it

The cache (gflow.native.build.cache_dir() / "deployed") is keyed by sha256 of the model's files,
the firmware's sources and the compiler's version: a second build of the same model compiles
nothing. The Arduino core is built once into the cache and shared by every image.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from ..native import cache as build_cache

FIRMWARE_DIR = Path(__file__).resolve().parents[2] / "firmware"
SKETCH = "gflow_deployed"
ARDUINO_CORE = Path("/usr/share/arduino/hardware/arduino/avr/cores/arduino/Arduino.h")
TOOLS = ("make", "avr-gcc", "avr-g++", "avr-objcopy", "avr-size")
SIZE = re.compile(r"flash (?P<flash>\d+) of (?P<flash_limit>\d+) bytes.*RAM (?P<ram>\d+) of (?P<ram_size>\d+) "
                  r"bytes \([\d.]+%; limit (?P<ram_limit>\d+)")
UPLOAD_BAUD = 115200      # Optiboot (Nanos from 2018); the old bootloader takes 57600


class ImageError(RuntimeError):
    """The image cannot be built (tools missing, the model does not compile or does not fit)."""


@dataclass(frozen=True)
class Image:
    elf: Path
    hex: Path
    model_id: str          # the first 8 hex digits of sha256(model.h + model.c): the device name's
    flash: int
    flash_limit: int
    ram: int
    ram_limit: int
    size_line: str
    built: bool            # False: taken from the cache

    def summary(self) -> str:
        return (f"image {self.model_id}: flash {self.flash:,} of {self.flash_limit:,} bytes "
                f"({100 * self.flash / self.flash_limit:.1f} %), static RAM {self.ram:,} of {self.ram_limit:,} "
                f"({100 * self.ram / self.ram_limit:.1f} %; the rest of the 2,048 kept for the stack)")


def missing_tools() -> list[str]:
    """What is missing to build an image (empty when everything is there)."""
    missing = [t for t in TOOLS if shutil.which(t) is None]
    if not ARDUINO_CORE.exists() and "ARDUINO_AVR" not in os.environ:
        missing.append("arduino-core-avr")
    if not (FIRMWARE_DIR / SKETCH / f"{SKETCH}.ino").exists():
        missing.append(f"the firmware sources ({FIRMWARE_DIR}: gflow runs from a clone for --target deployed)")
    return missing


def model_id(header: str, source: str) -> str:
    return hashlib.sha256(header.encode() + source.encode()).hexdigest()[:8]


def _firmware_digest() -> str:
    h = hashlib.sha256()
    for path in sorted((FIRMWARE_DIR / SKETCH).iterdir()) + [FIRMWARE_DIR / "Makefile"]:
        if path.is_file():
            h.update(path.name.encode() + b"\0" + path.read_bytes())
    version = subprocess.run(["avr-gcc", "--version"], capture_output=True, text=True).stdout.splitlines()[:1]
    h.update("".join(version).encode())
    return h.hexdigest()


def cache_root() -> Path:
    from ..native.build import cache_dir
    return cache_dir() / "deployed"


def build(header: str, source: str, *, quiet: bool = True, cache: Path | None = None) -> Image:
    """The image of a model given as the text of model.h and model.c (cached)."""
    missing = missing_tools()
    if missing:
        raise ImageError("cannot build the deployed image: missing " + ", ".join(missing)
                         + "\n  fix: install the AVR toolchain (.ci/install-avr.sh; firmware/README.md, Building)")
    root = cache or cache_root()
    key = hashlib.sha256((_firmware_digest() + model_id(header, source) + header + source).encode()).hexdigest()[:16]
    where = root / key
    model_dir, out = where / "model", where / "out"
    root.mkdir(parents=True, exist_ok=True)
    with open(root / ".lock", "w") as lock:          # two runs building at once take turns
        fcntl.flock(lock, fcntl.LOCK_EX)
        elf, hexfile = out / f"{SKETCH}.elf", out / f"{SKETCH}.hex"
        built = not (hexfile.exists() and (where / "size.txt").exists())
        if built:
            model_dir.mkdir(parents=True, exist_ok=True)
            (model_dir / "model.h").write_text(header)
            (model_dir / "model.c").write_text(source)
            line = _make(model_dir, out, root / "avr", quiet)
            (where / "size.txt").write_text(line + "\n")
            build_cache.prune_images(root)
        else:
            build_cache.touch(where)
        line = (where / "size.txt").read_text().strip()
    m = SIZE.search(line)
    if not m:
        raise ImageError(f"cannot read the size line make printed: {line!r}")
    return Image(elf, hexfile, model_id(header, source), int(m["flash"]), int(m["flash_limit"]), int(m["ram"]),
                 int(m["ram_limit"]), line, built)


def build_dir(model_dir: Path, **kw) -> Image:
    """The image of the model.h / model.c in model_dir."""
    return build((model_dir / "model.h").read_text(), (model_dir / "model.c").read_text(), **kw)


def _make(model_dir: Path, out: Path, core_build: Path, quiet: bool) -> str:
    cmd = ["make", "-C", str(FIRMWARE_DIR), "deployed", f"MODEL_DIR={model_dir}", f"DEPLOY_OUT={out}",
           f"BUILD={core_build}"]
    if not quiet:
        print(" ".join(cmd), file=sys.stderr)
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    text = proc.stdout + proc.stderr
    sizes = [ln for ln in proc.stdout.splitlines() if SIZE.search(ln)]
    if proc.returncode != 0:
        over = [ln for ln in proc.stdout.splitlines() if ln.startswith("error: ")]
        if sizes and over:
            raise ImageError(f"the deployed image does not fit the Nano: {sizes[-1].split(': ', 1)[1]}\n"
                             f"{over[0]}\n  fix: log fewer signals, or run a smaller diagram on the board")
        raise ImageError(f"building the deployed image failed ({' '.join(cmd)}):\n{text.strip()}")
    if not sizes:
        raise ImageError(f"make printed no size line:\n{text.strip()}")
    return sizes[-1]


def flash_command(image: Image, port: str, upload_baud: int = UPLOAD_BAUD) -> list[str]:
    """avrdude's command line that writes the image to a Nano on port (through its bootloader)."""
    return ["avrdude", "-p", "atmega328p", "-c", "arduino", "-P", port, "-b", str(upload_baud), "-D",
            "-U", f"flash:w:{image.hex}:i"]


def flash(image: Image, port: str, *, upload_baud: int = UPLOAD_BAUD, out=sys.stderr) -> bool:
    """Print avrdude's command line and run it where avrdude exists; True when it ran and succeeded."""
    cmd = flash_command(image, port, upload_baud)
    print(" ".join(cmd), file=out)
    if shutil.which("avrdude") is None:
        print("avrdude is not installed: run that line where it is (or flash the HEX with the Arduino IDE)",
              file=out)
        return False
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if proc.returncode != 0:
        raise ImageError(f"avrdude failed ({proc.returncode}):\n{(proc.stdout + proc.stderr).strip()[-2000:]}\n"
                         f"  fix: check the port; a Nano with the old bootloader takes 57600 (-b 57600)")
    return True
