"""The block library: imports every module of gflow.blocks (the repository's blocks/ folder) so their classes register."""

from __future__ import annotations

import importlib
import pkgutil

from .block import REGISTRY

_loaded = False


def load_library() -> dict:
    """Import gflow.blocks' modules once; returns the registry (type name -> class)."""
    global _loaded
    if not _loaded:
        from . import blocks
        for mod in sorted(m.name for m in pkgutil.iter_modules(blocks.__path__)):
            if not mod.startswith("_"):
                importlib.import_module(f"{blocks.__name__}.{mod}")
        _loaded = True
    return REGISTRY
