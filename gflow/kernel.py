"""Kernels: a block's behaviour as straight-line statements on Python floats, fused into one run's hot path.

A block's pure methods are written with numpy so that one code path runs a single run and a
batch of variants alike. For a single run that costs one Python call and a few small arrays
per block and per derivative evaluation, several times the arithmetic itself. A block may
therefore also give its `kernel(p)`: the same arithmetic as statements on floats, which
compile.py pastes, renamed, into one generated function per evaluation mode (the way
Simulink Coder inlines a block's TLC template). Blocks without a kernel are called as before,
in the same function; the contract test checks every kernel against the block's methods.

Names a kernel may use: `t` (time), `u0, u1, ...` (inputs), `x0, x1, ...` (its state),
`y0, y1, ...` (its outputs, which `output` assigns), `dx0, dx1, ...` (its derivatives, which
`derivative` assigns), `w0, w1, ...` (its temporaries), `m0, m1, ...` (its modes, held over
the step: see Block.n_modes), `nm0, nm1, ...` (the modes from here on, which `modes` assigns),
and the helpers of HELPERS.
Parameter values enter as literals written by `lit` (in a batch, a value that differs
between variants enters as `LA[k]`, an array over them: see array_literals). The arithmetic is limited to what
cannot raise on floats where numpy would return inf or nan: +, -, *, division by a non-zero
literal, comparisons and conditional expressions (no `/` by a signal, no `**`, no `math.exp`).
NaN must propagate as it does through the numpy methods (write `a if a > b else b`, whose
comparison is False for NaN, in the order that keeps a NaN input).
"""

from __future__ import annotations

import math
import re
from contextlib import contextmanager
from dataclasses import dataclass
from numbers import Real

import numpy as np

HELPERS = {"sin": math.sin, "cos": math.cos, "INF": math.inf, "NAN": math.nan}
NAME = re.compile(r"\b(dx|nm|u|x|y|w|m)(\d+)\b")


@dataclass(frozen=True)
class Kernel:
    """Statements computing a block's outputs and, for continuous blocks, its derivatives."""

    output: tuple[str, ...] = ()
    derivative: tuple[str, ...] = ()
    modes: tuple[str, ...] = ()  # blocks with modes: nm0.. from u, x (as Block.modes)


class NotScalar(Exception):
    """A parameter is not one number (a batch of variants): the block runs through its methods."""


_ARRAYS: list | None = None  # while a batch's kernels are written: the per-variant values lit() names


@contextmanager
def array_literals(table: list):
    """While kernels are written for a batch, lit() of one value per variant (a 1-D float array)
    appends it to table and writes `LA[k]`, its place there, instead of raising NotScalar."""
    global _ARRAYS
    before, _ARRAYS = _ARRAYS, table
    try:
        yield table
    finally:
        _ARRAYS = before


def lit(v) -> str:
    """A number as Python source that evaluates to exactly that float (inf and nan by name)."""
    if isinstance(v, bool) or not isinstance(v, Real):
        try:
            if getattr(v, "ndim", 1) != 0:
                a = np.asarray(v)
                if _ARRAYS is not None and a.ndim == 1 and a.dtype.kind == "f":
                    _ARRAYS.append(a)
                    return f"LA[{len(_ARRAYS) - 1}]"
                raise NotScalar(repr(v))
        except TypeError:
            raise NotScalar(repr(v)) from None
    f = float(v)
    if math.isnan(f):
        return "NAN"
    if math.isinf(f):
        return "INF" if f > 0 else "(-INF)"
    return f"({f!r})" if f < 0 else repr(f)


def poly(terms) -> str:
    """sum of coef * name over (coef, name) pairs, zero coefficients left out, in the given order."""
    parts = [f"{lit(c)} * {n}" for c, n in terms if float(c) != 0.0]
    return " + ".join(parts) if parts else "0.0"


def rename(line: str, names: dict[str, str]) -> str:
    """The statement with its kernel names replaced (names maps 'u0' -> 's3', ...)."""
    def sub(m: re.Match) -> str:
        key = m.group(0)
        try:
            return names[key]
        except KeyError:
            raise ValueError(f"kernel statement uses '{key}', which this block does not have: {line!r}") from None
    return NAME.sub(sub, line)
