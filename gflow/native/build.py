"""Compiling C source into a shared library, cached, and loading it with ctypes.

`compiler()` is the machine's C compiler as a command (CC, which may carry flags, else cc,
gcc or clang on PATH; None when there is none). `load(source)` compiles the source with
FLAGS (no -ffast-math or -fno-math-errno: libm's semantics are the Python path's), caches the
library under sha256(source, compiler identity, flags) in `cache_dir()`, and loads it: a
second load of the same source, in this process or another, compiles nothing (the cache keeps
its 1,000 most recently used libraries: gflow.native.cache). Each build
writes to temporary files in the cache directory and renames them into place, so processes
building the same source at once each get a whole library. A failing compile raises
BuildError with the compiler's stderr.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shlex
import shutil
import tempfile
import threading
from functools import lru_cache
from pathlib import Path

from ..errors import GflowError
from . import cache

FLAGS = ("-O2", "-fPIC", "-shared", "-ffp-contract=off")
LIBS = ("-lm",)
CANDIDATES = ("cc", "gcc", "clang")
COMPILE_TIMEOUT_S = 120.0

_loaded: dict[str, ctypes.CDLL] = {}
_lock = threading.Lock()


class BuildError(GflowError, RuntimeError):
    """The C compiler failed on generated source (a bug of gflow's, or a broken compiler)."""

    def __init__(self, message: str, *, command: list[str] | None = None, stderr: str = ""):
        self.command = command or []
        self.stderr = stderr
        super().__init__(message + (f"\n{stderr.strip()}" if stderr.strip() else ""))


def compiler() -> list[str] | None:
    """The C compiler command: $CC split as a shell would (flags kept), else the first of cc, gcc,
    clang on PATH; None when $CC names no program or none is found."""
    cc = os.environ.get("CC", "").strip()
    if cc:
        cmd = shlex.split(cc)
        path = shutil.which(cmd[0])
        return [path, *cmd[1:]] if path else None
    for name in CANDIDATES:
        path = shutil.which(name)
        if path:
            return [path]
    return None


@lru_cache(maxsize=16)
def _identity(cmd: tuple[str, ...], stamp: tuple) -> str:
    """What names the compiler in the cache key: its command, resolved path and `--version` text; the
    text is kept in the cache directory under the program's path, size and time, so a process that
    finds it there runs nothing (a new compiler at the path has another size or time)."""
    memo = cache_dir() / f"cc_{hashlib.sha256(repr((cmd, stamp)).encode()).hexdigest()[:24]}.id"
    try:
        return memo.read_text(encoding="utf-8")
    except OSError:
        pass
    import subprocess  # here: a cached run starts no process and need not import it
    try:
        out = subprocess.run([*cmd, "--version"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        out = ""
    text = "\0".join([*cmd, os.path.realpath(cmd[0]), out])
    _write_atomically(memo, text)
    return text


def identity(cmd: list[str]) -> str:
    real = os.path.realpath(cmd[0])
    try:
        st = os.stat(real)
        stamp = (real, st.st_size, st.st_mtime_ns)
    except OSError:
        stamp = (real, 0, 0)
    return _identity(tuple(cmd), stamp)


def _write_atomically(path: Path, text: str) -> None:
    """text in path, written to a temporary file beside it and renamed; nothing when the directory is not writable."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    except OSError:
        pass


def cache_dir() -> Path:
    """$GFLOW_CACHE_DIR, else $XDG_CACHE_HOME/gflow, else ~/.cache/gflow."""
    if os.environ.get("GFLOW_CACHE_DIR"):
        return Path(os.environ["GFLOW_CACHE_DIR"])
    if os.environ.get("XDG_CACHE_HOME"):
        return Path(os.environ["XDG_CACHE_HOME"]) / "gflow"
    return Path.home() / ".cache" / "gflow"


def key(source: str, cmd: list[str]) -> str:
    """The cache key of source built by cmd: sha256 of the source, the compiler's identity and FLAGS."""
    h = hashlib.sha256()
    for part in (source, identity(cmd), *FLAGS, *LIBS):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()


def library_path(source: str, cmd: list[str] | None = None) -> Path:
    """Where the library of source lives in the cache (whether built or not)."""
    cmd = cmd or compiler()
    if cmd is None:
        raise BuildError("no C compiler found (set CC, or install cc, gcc or clang)")
    return cache_dir() / f"gf_{key(source, cmd)[:32]}.so"


def build(source: str, cmd: list[str] | None = None) -> Path:
    """The cached library of source, compiled first when it is not in the cache."""
    cmd = cmd or compiler()
    if cmd is None:
        raise BuildError("no C compiler found (set CC, or install cc, gcc or clang)")
    lib = library_path(source, cmd)
    if lib.exists():
        cache.touch(lib)
        return lib
    try:
        lib.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_c = tempfile.mkstemp(prefix=lib.stem + ".", suffix=".c", dir=lib.parent)
    except OSError as e:
        raise BuildError(f"cannot write the cache directory {lib.parent}: {e.strerror or e} "
                         "(set GFLOW_CACHE_DIR to a writable directory)") from None
    tmp_so = tmp_c[:-2] + ".so.tmp"
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(source)
        command = [*cmd, *FLAGS, "-o", tmp_so, tmp_c, *LIBS]
        import subprocess
        try:
            done = subprocess.run(command, capture_output=True, text=True, timeout=COMPILE_TIMEOUT_S)
        except (OSError, subprocess.SubprocessError) as e:
            raise BuildError(f"the C compiler could not run: {e}", command=command) from None
        if done.returncode != 0 or not os.path.exists(tmp_so):
            raise BuildError(f"the C compiler failed (exit status {done.returncode}) on generated source; "
                             f"it is kept in {tmp_c}", command=command, stderr=done.stderr)
        os.replace(tmp_so, lib)  # atomic: a reader sees no library or a whole one
        os.replace(tmp_c, lib.with_suffix(".c"))  # the source beside it, for a reader of the cache
    finally:
        if os.path.exists(tmp_so):
            os.unlink(tmp_so)
    cache.prune_libraries(lib.parent)
    return lib


def load(source: str) -> ctypes.CDLL:
    """The source compiled (or found in the cache) and loaded; once per process for each source."""
    cmd = compiler()
    if cmd is None:
        raise BuildError("no C compiler found (set CC, or install cc, gcc or clang)")
    k = key(source, cmd)
    with _lock:
        lib = _loaded.get(k)
        if lib is None:
            path = build(source, cmd)
            try:
                lib = ctypes.CDLL(str(path))
            except OSError:
                if path.exists():
                    raise
                lib = ctypes.CDLL(str(build(source, cmd)))  # another process pruned it just now
            _loaded[k] = lib
        return lib
