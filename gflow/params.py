"""Parameter types: how a value written in a diagram becomes the value a block declared.

Each type converts what YAML gave (PyYAML reads `1e-4` as a string, `[1, 2]` as a list of
ints) into the declared kind or raises ParamTypeError saying what was expected. Checks
(`gt`, `choices`, ...) are declared on the Param, not coded: see gflow.block.Param.
"""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np


MAX_PORTS = 1000  # most inputs of a block whose count is a parameter (logic, min_max): docs/format.md, Limits


class ParamTypeError(ValueError):
    """A value is not of the declared kind; the message says what was expected."""


def _is_number_text(v: Any) -> bool:
    return isinstance(v, str) and re.fullmatch(
        r"\s*[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?\s*|\s*[-+]?(inf|infinity|nan)\s*", v,
        re.IGNORECASE) is not None


def to_float(v: Any, *, finite: bool = False) -> float:
    """v as a float: a number or number text; finite=True refuses nan, inf and what overflows to inf."""
    if isinstance(v, bool):
        raise ParamTypeError(f"expected a number, got the boolean {str(v).lower()}")
    if isinstance(v, (int, float, np.integer, np.floating)) or _is_number_text(v):
        try:
            f = float(v)
        except OverflowError:  # an int of more than 308 digits
            raise ParamTypeError(f"the number {_short(v)} is too large (floats reach 1.8e308)") from None
        if finite and not math.isfinite(f):
            raise ParamTypeError(f"expected a finite number, got {_short(v)}" + (
                " (it is larger than floats reach, 1.8e308)" if _is_number_text(v) and not _named_special(v)
                else ""))
        return f
    raise ParamTypeError(f"expected a number, got {_describe(v)}")


def _named_special(v: str) -> bool:
    return v.strip().lstrip("+-").lower() in ("inf", "infinity", "nan")


def _short(v: Any) -> str:
    text = v.strip() if isinstance(v, str) else str(v)
    what = "digits" if text.lstrip("+-").isdigit() else "characters"
    return text if len(text) <= 24 else f"{text[:12]}...{text[-6:]} ({len(text)} {what})"


def _describe(v: Any) -> str:
    if v is None:
        return "nothing (null)"
    if isinstance(v, str):
        return f"the text '{v}'"
    if isinstance(v, list):
        return f"a list of {len(v)} item{'s' if len(v) != 1 else ''}"
    if isinstance(v, dict):
        return "a mapping"
    return f"{type(v).__name__} {v!r}"


class ParamType:
    """The kind of a parameter: a name for the docs and a conversion."""

    name = "value"

    def convert(self, v: Any) -> Any:
        return v

    def show(self, v: Any) -> str:
        """The value as a user would write it in a diagram (for docs and `gflow blocks`)."""
        if isinstance(v, bool):
            return str(v).lower()
        if isinstance(v, float):
            return f"{v:g}"
        if v is None:
            return "none"
        return str(v)

    def __repr__(self) -> str:
        return self.name


class FloatType(ParamType):
    """A real number, finite unless declared with finite=False (a limit: -inf and inf mean none)."""

    name = "float"

    def __init__(self, finite: bool = True):
        self.finite = finite

    def convert(self, v):
        f = to_float(v, finite=self.finite)
        if f != f:
            raise ParamTypeError("expected a number or -inf/inf, got nan")
        return f


class IntType(ParamType):
    name = "int"

    def convert(self, v):
        if isinstance(v, bool):
            raise ParamTypeError("expected a whole number, got a boolean")
        if isinstance(v, (int, np.integer)):
            return int(v)
        f = to_float(v)
        if not math.isfinite(f) or f != int(f):
            raise ParamTypeError(f"expected a whole number, got {v!r}")
        return int(f)


class BoolType(ParamType):
    name = "bool"

    def convert(self, v):
        if isinstance(v, bool):
            return v
        raise ParamTypeError(f"expected true or false, got {_describe(v)}")


class StrType(ParamType):
    name = "text"

    def convert(self, v):
        if isinstance(v, str):
            return v
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return str(v)
        raise ParamTypeError(f"expected text, got {_describe(v)}")


class PathType(StrType):
    """A file path; a relative one is relative to the diagram file that writes it."""

    name = "path"


class VectorType(ParamType):
    """A list of finite numbers; a single number is a list of one."""

    name = "list of float"

    def convert(self, v):
        if isinstance(v, (list, tuple)):
            fast = _plain_numbers(v)
            if fast is not None:
                return fast
            out = []
            for i, item in enumerate(v):
                try:
                    out.append(to_float(item, finite=True))
                except ParamTypeError as e:
                    raise ParamTypeError(f"item {i}: {e}") from None
            return np.array(out, dtype=float)
        return np.array([to_float(v, finite=True)], dtype=float)

    def show(self, v):
        return "[" + ", ".join(f"{x:g}" for x in np.ravel(v)) + "]"


def _plain_numbers(v) -> np.ndarray | None:
    """v as an array when it holds only finite Python ints and floats (a long list: at C speed), else None."""
    if not all(type(x) is float or type(x) is int for x in v):  # not bool, not text
        return None
    try:
        arr = np.array(v, dtype=float)
    except OverflowError:
        return None
    return arr if np.isfinite(arr).all() else None


class ComplexVectorType(ParamType):
    """A list of s- or z-plane locations: numbers, or text such as '-4.05+77.31j'."""

    name = "list of complex"

    @staticmethod
    def _one(item):
        if isinstance(item, bool):
            raise ParamTypeError("expected a number, got a boolean")
        if isinstance(item, (int, float)):
            return complex(to_float(item, finite=True))
        if isinstance(item, str):
            try:
                c = complex(item.replace(" ", "").replace("i", "j"))
            except ValueError:
                pass
            else:
                if not (math.isfinite(c.real) and math.isfinite(c.imag)):
                    raise ParamTypeError(f"expected a finite location, got {_short(item)}")
                return c
        raise ParamTypeError(f"expected a number or a complex like '-4+77j', got {_describe(item)}")

    def convert(self, v):
        items = v if isinstance(v, (list, tuple)) else [v]
        out = []
        for i, item in enumerate(items):
            try:
                out.append(self._one(item))
            except ParamTypeError as e:
                raise ParamTypeError(f"item {i}: {e}") from None
        return np.array(out, dtype=complex)

    def show(self, v):
        def one(c):
            return f"{c.real:g}" if c.imag == 0 else f"{c.real:g}{c.imag:+g}j"
        return "[" + ", ".join(one(c) for c in np.ravel(v)) + "]"


class MatrixType(ParamType):
    """A list of rows (lists of numbers); a number is a 1x1 matrix, a flat list one row."""

    name = "matrix"

    def convert(self, v):
        if not isinstance(v, (list, tuple)):
            return np.array([[to_float(v, finite=True)]])
        if len(v) == 0:
            return np.zeros((0, 0))
        if all(not isinstance(r, (list, tuple)) for r in v):
            return VectorType().convert(v).reshape(1, -1)
        rows = []
        for i, r in enumerate(v):
            if not isinstance(r, (list, tuple)):
                raise ParamTypeError(f"row {i} is not a list; write every row as [a, b, ...]")
            try:
                rows.append(VectorType().convert(r))
            except ParamTypeError as e:
                raise ParamTypeError(f"row {i}, {e}") from None
        widths = {len(r) for r in rows}
        if len(widths) != 1:
            raise ParamTypeError(f"rows have different lengths {sorted(widths)}")
        return np.array(rows)

    def show(self, v):
        return "[" + ", ".join("[" + ", ".join(f"{x:g}" for x in row) + "]" for row in v) + "]"


class Optional(ParamType):
    """Another type, or none (YAML `null`, `~` or the word none)."""

    def __init__(self, inner: ParamType):
        self.inner = inner
        self.name = f"{inner.name} or none"

    def convert(self, v):
        if v is None or (isinstance(v, str) and v.strip().lower() in ("none", "null")):
            return None
        return self.inner.convert(v)

    def show(self, v):
        return "none" if v is None else self.inner.show(v)


FLOAT = FloatType()
LIMIT = FloatType(finite=False)  # a bound: -inf and inf are allowed (no bound), nan is not
INT = IntType()
BOOL = BoolType()
STR = StrType()
VECTOR = VectorType()
COMPLEX_VECTOR = ComplexVectorType()
MATRIX = MatrixType()
OPT_FLOAT = Optional(FLOAT)
OPT_LIMIT = Optional(LIMIT)
OPT_INT = Optional(INT)
OPT_VECTOR = Optional(VECTOR)
OPT_MATRIX = Optional(MATRIX)
OPT_STR = Optional(STR)
PATH = PathType()
OPT_PATH = Optional(PATH)
