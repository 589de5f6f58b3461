"""Building and caching C (gflow/native/build.py): the compiler found as CC (with its flags) or on PATH,
a second load compiling nothing (the compiler's invocations counted through a CC wrapper), a new source
or compiler compiling again, processes building the same source at once, a failing compile's stderr kept,
and no compiler at all."""

from __future__ import annotations

import ctypes
import os
import shutil
import stat
import subprocess
import sys

import pytest

from gflow.native import build

CC = build.compiler()
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler on this machine")


def _source(tag: str) -> str:
    return f"int gf_answer(void) {{ return {len(tag)}; }}\nconst char *gf_tag = \"{tag}\";\n"


@pytest.fixture
def counted(tmp_path, monkeypatch):
    """CC set to a wrapper that counts its compiles (not its --version) in a file, cache in tmp_path."""
    log = tmp_path / "compiles.log"
    wrapper = tmp_path / "countcc"
    wrapper.write_text(f"#!/bin/sh\ncase \" $* \" in *\" -shared \"*) echo x >> {log};; esac\nexec {CC[0]} \"$@\"\n")
    wrapper.chmod(wrapper.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setenv("CC", str(wrapper))
    monkeypatch.setenv("GFLOW_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(build, "_loaded", {})

    def count() -> int:
        return len(log.read_text().split()) if log.exists() else 0
    return count


def test_a_second_load_compiles_nothing(counted, monkeypatch):
    lib = build.load(_source("one"))
    assert lib.gf_answer() == 3 and counted() == 1
    monkeypatch.setattr(build, "_loaded", {})  # as a new process: only the cache on disk
    assert build.load(_source("one")).gf_answer() == 3
    assert counted() == 1
    code = "from gflow.native import build; import sys; sys.exit(build.load(%r).gf_answer())" % _source("one")
    assert subprocess.run([sys.executable, "-c", code], env=os.environ.copy()).returncode == 3
    assert counted() == 1


def test_a_changed_source_or_compiler_compiles_again(counted, monkeypatch, tmp_path):
    build.load(_source("one"))
    build.load(_source("three"))
    assert counted() == 2
    monkeypatch.setenv("CC", os.environ["CC"] + " -DGF_SOMETHING=1")  # CC may carry flags: another compiler
    assert build.compiler()[1:] == ["-DGF_SOMETHING=1"]
    build.load(_source("one"))
    assert counted() == 3
    libs = sorted(p.name for p in (tmp_path / "cache").iterdir() if p.suffix == ".so")
    assert len(libs) == 3 and not any(".tmp" in p.name for p in (tmp_path / "cache").iterdir())


def test_processes_building_one_source_at_once_each_get_a_whole_library(counted, tmp_path):
    code = ("from gflow.native import build; import sys; "
            "sys.exit(0 if build.load(%r).gf_answer() == 8 else 1)") % _source("together")
    procs = [subprocess.Popen([sys.executable, "-c", code], env=os.environ.copy()) for _ in range(4)]
    assert [p.wait(timeout=120) for p in procs] == [0] * 4
    cache = tmp_path / "cache"
    assert [p.suffix for p in sorted(cache.iterdir())].count(".so") == 1
    assert not [p for p in cache.iterdir() if p.name.endswith(".tmp")]
    assert 1 <= counted() <= 4  # each may have compiled; none saw half a library


def test_a_failing_compile_raises_build_error_with_the_compilers_stderr(counted):
    with pytest.raises(build.BuildError) as e:
        build.load("int broken( {\n")
    assert e.value.stderr and "error" in e.value.stderr and e.value.stderr.strip() in str(e.value)
    assert "-ffp-contract=off" in e.value.command


def test_no_compiler_is_none(monkeypatch, tmp_path):
    monkeypatch.setenv("CC", "no-such-compiler-gflow")
    assert build.compiler() is None
    monkeypatch.delenv("CC")
    monkeypatch.setenv("PATH", str(tmp_path))
    assert build.compiler() is None
    with pytest.raises(build.BuildError, match="no C compiler"):
        build.load(_source("none"))


def test_cc_else_the_first_on_path(monkeypatch):
    monkeypatch.delenv("CC", raising=False)
    found = [shutil.which(n) for n in build.CANDIDATES if shutil.which(n)]
    assert build.compiler() == [found[0]]
    monkeypatch.setenv("CC", "gcc -O0")
    if shutil.which("gcc"):
        assert build.compiler() == [shutil.which("gcc"), "-O0"]


def test_the_flags_keep_ieee_and_libm_semantics():
    """No contraction into fused multiply-adds (the C must round as Python does), no fast-math and no
    -fno-math-errno."""
    assert set(build.FLAGS) >= {"-O2", "-fPIC", "-shared", "-ffp-contract=off"}
    assert not any(f in build.FLAGS for f in ("-ffast-math", "-fno-math-errno", "-Ofast"))


def test_the_cache_directory(monkeypatch, tmp_path):
    monkeypatch.setenv("GFLOW_CACHE_DIR", str(tmp_path / "a"))
    assert build.cache_dir() == tmp_path / "a"
    monkeypatch.delenv("GFLOW_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "x"))
    assert build.cache_dir() == tmp_path / "x" / "gflow"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "h"))
    assert build.cache_dir() == tmp_path / "h" / ".cache" / "gflow"


def test_a_loaded_library_is_a_ctypes_cdll(counted):
    lib = build.load(_source("cd"))
    assert isinstance(lib, ctypes.CDLL)
    assert ctypes.c_char_p.in_dll(lib, "gf_tag").value == b"cd"


def test_an_unwritable_cache_is_a_build_error(counted, monkeypatch, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    monkeypatch.setenv("GFLOW_CACHE_DIR", str(blocker / "cache"))
    with pytest.raises(build.BuildError, match="GFLOW_CACHE_DIR"):
        build.load(_source("nowhere"))


def test_the_cache_keeps_its_most_recently_used_libraries(counted, monkeypatch, tmp_path):
    """Beyond the limit a new build drops the least recently used libraries (and their sources) down
    to 80 % of it; a library used since is kept, and a dropped one is built again when asked for."""
    from gflow.native import cache
    monkeypatch.setattr(cache, "LIBRARIES", 5)
    paths = []
    for k in range(5):
        paths.append(build.build(_source(f"lib{k}" + "x" * k)))
        os.utime(paths[-1], (1000.0 + k, 1000.0 + k))  # built long ago, in this order
    monkeypatch.setattr(build, "_loaded", {})
    build.load(_source("lib0"))  # the oldest, used now
    assert counted() == 5
    build.build(_source("new one"))  # the sixth: 4 are kept (80 % of 5), the oldest unused dropped
    left = sorted(p.name for p in (tmp_path / "cache").glob("gf_*.so"))
    assert len(left) == 4 and paths[0].name in left and paths[1].name not in left and paths[2].name not in left
    assert not paths[1].with_suffix(".c").exists() and paths[0].with_suffix(".c").exists()
    monkeypatch.setattr(build, "_loaded", {})
    assert build.load(_source("lib1x")).gf_answer() == 5 and counted() == 7  # built again


def test_the_image_cache_keeps_its_most_recently_used_images(tmp_path):
    from gflow.native import cache
    root = tmp_path / "deployed"
    (root / "avr").mkdir(parents=True)  # the shared core build: never dropped
    names = [f"{k:016x}" for k in range(6)]
    for k, name in enumerate(names):
        (root / name / "out").mkdir(parents=True)
        os.utime(root / name, (2000.0 + k, 2000.0 + k))
    cache.touch(root / names[0])
    dropped = cache.prune_images(root, most=5)
    assert sorted(p.name for p in dropped) == names[1:3]
    assert sorted(p.name for p in root.iterdir()) == sorted(["avr", names[0], *names[3:]])
    assert cache.prune_images(root, most=5) == []  # within the limit: nothing


def test_the_cache_never_drops_what_was_used_within_the_grace(tmp_path):
    """A simulated chip runs its image's ELF from the cache while other runs build: an entry used in
    the last hour stays, however full the cache."""
    from gflow.native import cache
    root = tmp_path / "deployed"
    names = [f"{k:016x}" for k in range(8)]
    for k, name in enumerate(names):
        (root / name).mkdir(parents=True)
        if k < 2:
            os.utime(root / name, (3000.0 + k, 3000.0 + k))  # long unused; the rest just built
    assert sorted(p.name for p in cache.prune_images(root, most=4)) == names[:2]
    assert sorted(p.name for p in root.iterdir()) == names[2:]
