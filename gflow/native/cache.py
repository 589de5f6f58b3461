"""How gflow's build caches stay bounded: each keeps its most recently used entries.

gflow.native.build caches one compiled library (and its source) per generated C source, and
gflow.deploy.image one folder per deployed image; a use of an entry touches it (its mtime), and
a cache that gains an entry beyond its limit drops its least recently used ones down to
KEEP of the limit, so a busy cache is not pruned at every build, but never one used in the last
GRACE_S: another process may be running it (a simulated chip loads its image's ELF, a long
session keeps a library's path). What is dropped is only ever a build product: the next use of
it compiles it again. A library dropped while another process is about to load it is built
again there (gflow.native.build.load).
"""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

LIBRARIES = 1000   # compiled libraries (about 50 kB each with their source)
IMAGES = 32        # deployed images (about 300 kB each)
KEEP = 0.8         # what a prune leaves, of the limit
GRACE_S = 3600.0   # an entry used this recently is never dropped


def touch(path: Path) -> None:
    """Mark an entry as used now (nothing when the cache is not writable)."""
    try:
        os.utime(path)
    except OSError:
        pass


def prune(entries: list[Path], most: int) -> list[Path]:
    """Drop the least recently used of entries (files, or folders) when there are more than most,
    down to KEEP * most, none used in the last GRACE_S; the ones dropped (those that could not be
    are kept, silently)."""
    if len(entries) <= most:
        return []
    dated = []
    for p in entries:
        try:
            dated.append((p.stat().st_mtime, str(p), p))
        except OSError:
            continue  # gone already (another process pruned it)
    dated.sort()
    recent = time.time() - GRACE_S
    dropped = []
    for used, _, p in dated[:max(len(dated) - int(KEEP * most), 0)]:
        if used > recent:
            break  # in use, and so is every later one
        try:
            shutil.rmtree(p) if p.is_dir() else p.unlink()
            dropped.append(p)
        except OSError:
            pass
    return dropped


def prune_libraries(root: Path, most: int | None = None) -> list[Path]:
    """The build cache's libraries (gf_*.so) beyond most (LIBRARIES), least recently used first, with
    their sources."""
    dropped = prune(sorted(root.glob("gf_*.so")), LIBRARIES if most is None else most)
    for lib in dropped:
        try:
            lib.with_suffix(".c").unlink()
        except OSError:
            pass
    return dropped


def prune_images(root: Path, most: int | None = None) -> list[Path]:
    """The deployed images' folders (named by 16 hex digits; the shared core build is not one) beyond
    most (IMAGES)."""
    def is_image(p: Path) -> bool:
        return p.is_dir() and len(p.name) == 16 and all(c in "0123456789abcdef" for c in p.name)
    try:
        folders = sorted(p for p in root.iterdir() if is_image(p))
    except OSError:
        return []
    return prune(folders, IMAGES if most is None else most)
