"""The Python-floats renderer: kernel statements as they are written, their names renamed.

A single run pastes these into its generated functions, the state unpacked into floats: the
statements of the form (gflow.codegen.form) mean the same on floats as on arrays, so nothing
is rewritten; `helpers` are the names the text needs in its namespace.
"""

from __future__ import annotations

import math

from .form import rename

NAMESPACE = {"sin": math.sin, "cos": math.cos, "abs": abs, "INF": math.inf, "NAN": math.nan}


def render(line: str, names: dict[str, str]) -> str:
    """The statement with its kernel names replaced by names (the text is not reparsed: a single
    run's compile stays cheap; the contract test checks every block's statements against the form)."""
    return rename(line, names)
