"""The Python-floats renderer: kernel statements as they are written, their names renamed.

A single run pastes these into its generated functions, the state unpacked into floats: the
statements of the form (gflow.codegen.form) mean the same on floats as on arrays, so nothing
is rewritten; `helpers` are the names the text needs in its namespace.
"""

from __future__ import annotations

import math
from bisect import bisect_right

from .form import rename


def interp(v, xs: tuple, ys: tuple) -> float:
    """The form's table lookup on one float, as numpy.interp computes it (the same slope and
    operations): held at the ends, exact at the points, NaN in gives NaN out."""
    if v != v:
        return v
    if v < xs[0]:
        return ys[0]
    if v >= xs[-1]:
        return ys[-1]
    j = bisect_right(xs, v) - 1
    if xs[j] == v:
        return ys[j]
    return (ys[j + 1] - ys[j]) / (xs[j + 1] - xs[j]) * (v - xs[j]) + ys[j]


def floor(v) -> float:
    """numpy.floor on one float: a float, and inf and NaN through (math.floor raises on them)."""
    return float(math.floor(v)) if v - v == 0 and v != 0 else v  # -0.0 stays -0.0, as numpy and C keep it


NAMESPACE = {"sin": math.sin, "cos": math.cos, "abs": abs, "floor": floor, "interp": interp, "INF": math.inf,
             "NAN": math.nan}


def render(line: str, names: dict[str, str]) -> str:
    """The statement with its kernel names replaced by names (the text is not reparsed: a single
    run's compile stays cheap; the contract test checks every block's statements against the form)."""
    return rename(line, names)
