"""Output paths, checked before the work starts: a format gflow writes, in a folder that can be written.

    check_output(args.plot, FIGURE_FORMATS, "--plot", command="run")   # UsageError (exit 2) otherwise

Every command that writes a file checks its paths first, so a long run is not lost to a typo
in `--plot`; what still fails while writing (a full disk) is reported with the path.
"""

from __future__ import annotations

import os
from typing import Sequence

from .errors import UsageError, closest

FIGURE_FORMATS = (".png", ".svg", ".pdf")
RUN_FORMATS = (".csv", ".npz")


def check_output(path: str, formats: Sequence[str], option: str, *, command: str) -> str:
    """The path's format (its extension, lower case) after checking it can be written; UsageError if not."""
    where = f"gflow {command}: {option} '{path}'"
    if os.path.isdir(path):
        raise UsageError(f"{where}: is a folder\n  fix: name a file, e.g. {os.path.join(path, 'out' + formats[0])}")
    ext = os.path.splitext(path)[1].lower()
    if ext not in formats:
        near = closest(ext, formats) if ext else None
        shown = f"a '{ext}' file" if ext else "a file without an extension"
        raise UsageError(f"{where}: gflow cannot write {shown}: the name must end in {_either(formats)}"
                         + (f"\n  fix: did you mean '{os.path.splitext(path)[0]}{near}'?" if near else ""))
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise UsageError(f"{where}: there is no folder '{folder}' to write it in\n"
                         f"  fix: create it (mkdir -p {folder}) or write the file elsewhere")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UsageError(f"{where}: the folder '{folder}' cannot be written\n  fix: check its permissions, "
                         "or write the file elsewhere")
    if os.path.exists(path) and not os.access(path, os.W_OK):
        raise UsageError(f"{where}: the file exists and cannot be written\n  fix: check its permissions, "
                         "or choose another name")
    return ext


def _either(formats: Sequence[str]) -> str:
    return formats[0] if len(formats) == 1 else ", ".join(formats[:-1]) + " or " + formats[-1]


def write_failed(command: str, path: str, e: OSError) -> str:
    """The message for a file that could not be written after all (its folder went away, a full disk)."""
    return f"gflow {command}: cannot write '{path}': {e.strerror or e}"
