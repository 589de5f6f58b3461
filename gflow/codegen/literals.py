"""Literal writers: how a block's kernel(p, w) writes its parameter values into its statements.

`w.lit(v)` is a number as source text; `w.poly(terms)` a sum of coefficient * name. A single
run's writer (FLOATS) writes floats exactly and refuses anything else (NotScalar: the block is
then called through its methods); a table writer (`TableLiterals(table)`, a batch's and the
derived methods') writes an array of values, one per variant, as `LA[k]`, its place in table.
"""

from __future__ import annotations

import math
from numbers import Real

import numpy as np

from .form import TABLE, NotScalar


def float_text(v) -> str:
    """A float as Python source that evaluates to exactly it (inf and nan by name)."""
    f = float(v)
    if math.isnan(f):
        return "NAN"
    if math.isinf(f):
        return "INF" if f > 0 else "(-INF)"
    return f"({f!r})" if f < 0 else repr(f)


def _scalar(v) -> bool:
    return (isinstance(v, Real) and not isinstance(v, bool)) or (isinstance(v, np.ndarray) and v.ndim == 0
                                                                 and v.dtype.kind in "fiu")


class FloatLiterals:
    """Writes one number per parameter (a single run); an array raises NotScalar."""

    def lit(self, v) -> str:
        if not _scalar(v):
            raise NotScalar(repr(v))
        return float_text(v)

    def is_zero(self, v) -> bool:
        """Whether the coefficient v is 0 for every variant (a term a sum may leave out)."""
        return _scalar(v) and float(v) == 0.0

    def is_one(self, v, sign: float = 1.0) -> bool:
        """Whether v is exactly sign (1 or -1) for every variant: the product may be left out."""
        return _scalar(v) and float(v) == sign

    def poly(self, terms) -> str:
        """sum of coef * name over (coef, name) pairs, in the given order: zero coefficients left out,
        a coefficient of +-1 written as a sign (exact in IEEE arithmetic: 1 * v is v)."""
        out = ""
        for c, name in terms:
            if self.is_zero(c):
                continue
            if self.is_one(c):
                term, sign = name, "+"
            elif self.is_one(c, -1.0):
                term, sign = name, "-"
            elif _scalar(c) and float(c) < 0 and math.isfinite(float(c)):
                term, sign = f"{float_text(-float(c))} * {name}", "-"
            else:
                term, sign = f"{self.lit(c)} * {name}", "+"
            out = (f"-{term}" if sign == "-" else term) if not out else f"{out} {sign} {term}"
        return out or "0.0"


class TableLiterals(FloatLiterals):
    """Writes a 1-D array of per-variant values as LA[k], appending it to table (a batch's literals)."""

    def __init__(self, table: list | None = None):
        self.table = [] if table is None else table

    def lit(self, v) -> str:
        if _scalar(v):
            return float_text(v)
        try:
            a = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            raise NotScalar(repr(v)) from None
        if a.ndim != 1:  # one value per variant, or the kernel cannot take it
            raise NotScalar(repr(v))
        self.table.append(a)
        return f"{TABLE}[{len(self.table) - 1}]"


FLOATS = FloatLiterals()
