"""The C renderer: a kernel statement of gflow.codegen.form as one C statement.

`render(line, names, real)` parses the checked statement and writes it back as C on `real`
("double" on the host, "float" on the AVR), every node parenthesized so C computes what the
Python-floats text computes, operation for operation (compiled with -ffp-contract=off: no
fused multiply-add), bit for bit but for a NaN's sign and payload (IEEE 754 leaves them open and
a compiler may write -a + b as b - a). The names of the kernel are replaced by `names` (as
python_floats.render does); the target is assigned, not declared (the emitter declares them).

- literals: a double as its shortest repr (which round-trips; an int literal too, as a double:
  `1/2` is 0.5 as in Python), on float each rounded once to the float nearest the double and
  written with enough digits to round-trip, with an `f` suffix;
- INF and NAN as GF_INF and GF_NAN (`prelude(real)` defines them), LA[k] as LA[k];
- `a if c else b` as (c ? a : b), each operand parenthesized already; a mode name as the test
  (`a if m0 else b`) is true when not 0, as Python's truth of a float is (NaN true): (M[k] != 0.0);
- `and`, `or`, `not` as &&, ||, !; True/False as 1/0; `==`/`!=` of truth values on C's ints;
- sin, cos, abs, floor as sin, cos, fabs, floor (sinf, cosf, fabsf, floorf on float); the table
  lookup interp(a, (x...), (y...)) as gf_interp (see the end of this module). Python's math.sin
  raises on an infinite argument where C returns NaN: the only construct whose Python-floats
  meaning is not total.

A further call of the form (a table lookup) is added to CALLS: name -> a function (node, writer)
-> C text, where writer.expr(node) is the C of a sub-expression and writer.real the type.
"""

from __future__ import annotations

import ast
import math
import re
import struct
from typing import Callable

from .form import INTERP, TABLE, parse

REALS = ("double", "float")
_NAME = re.compile(r"(dx|nm|u|x|y|w|m)\d+")
_BINOP = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}
_CMP = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!="}
_MATH = {"double": {"sin": "sin", "cos": "cos", "abs": "fabs", "floor": "floor"},
         "float": {"sin": "sinf", "cos": "cosf", "abs": "fabsf", "floor": "floorf"}}
# further calls of the form: name -> (the ast.Call, the writer) -> C text (see the docstring)
CALLS: dict[str, Callable[[ast.Call, "Writer"], str]] = {}


def prelude(real: str = "double") -> str:
    """The lines a translation unit of rendered statements starts with: math.h and GF_INF, GF_NAN."""
    cast = "(double)" if real == "double" else "(float)"
    return (f"#include <math.h>\n#define GF_INF ({cast}INFINITY)\n#define GF_NAN ({cast}NAN)\n"
            + interp_helper(real))


def literal(v, real: str = "double") -> str:
    """The number v as a C literal of type real: exact on double, the nearest float on float."""
    f = float(v)
    if real == "float":
        try:
            f = struct.unpack("f", struct.pack("f", f))[0]  # rounds to nearest, ties to even
        except OverflowError:  # beyond the largest float: struct refuses, IEEE rounds to infinity
            f = math.copysign(math.inf, f)
    if math.isnan(f):
        return "GF_NAN"
    if math.isinf(f):
        return "GF_INF" if f > 0 else "(-GF_INF)"
    if real == "float":
        text = _float_digits(f)
        text = text if any(c in text for c in ".en") else text + ".0"
        text += "f"
    else:
        text = repr(f)
    return f"({text})" if f < 0 or (f == 0 and math.copysign(1.0, f) < 0) else text


def _float_digits(f: float) -> str:
    """The shortest decimal that reads back as the float f (a double holding a float value)."""
    for digits in range(1, 10):
        text = f"{f:.{digits}g}"
        if struct.unpack("f", struct.pack("f", float(text)))[0] == f:
            return text
    return f"{f:.9g}"


def render(line: str, names: dict[str, str], real: str = "double") -> str:
    """The statement `name = expression` as one C statement, its kernel names replaced by names."""
    if real not in REALS:
        raise ValueError(f"real must be one of {REALS}, not {real!r}")
    stmt = parse(line)
    return f"{_name(stmt.targets[0].id, names, line)} = {Writer(names, real, line).expr(stmt.value)};"


def _name(key: str, names: dict[str, str], line: str) -> str:
    if key == "t":
        return "t"
    try:
        return names[key]
    except KeyError:
        raise ValueError(f"kernel statement uses '{key}', which this block does not have: {line!r}") from None


class Writer:
    """The C of the expressions of one statement (real: 'double' or 'float')."""

    def __init__(self, names: dict[str, str], real: str, line: str):
        self.names, self.real, self.line = names, real, line

    def expr(self, node: ast.AST) -> str:
        method = getattr(self, "_" + type(node).__name__, None)
        if method is None:
            raise ValueError(f"kernel statement {self.line!r}: no C form for {ast.unparse(node)!r}")
        return method(node)

    def _Constant(self, node: ast.Constant) -> str:
        if isinstance(node.value, bool):
            return "1" if node.value else "0"
        return literal(node.value, self.real)

    def _Name(self, node: ast.Name) -> str:
        if node.id == "INF":
            return "GF_INF"
        if node.id == "NAN":
            return "GF_NAN"
        return _name(node.id, self.names, self.line)

    def _Subscript(self, node: ast.Subscript) -> str:
        return f"{TABLE}[{node.slice.value}]"

    def _BinOp(self, node: ast.BinOp) -> str:
        return f"({self.expr(node.left)} {_BINOP[type(node.op)]} {self.expr(node.right)})"

    def _UnaryOp(self, node: ast.UnaryOp) -> str:
        op = {ast.USub: "-", ast.UAdd: "+", ast.Not: "!"}[type(node.op)]
        return f"({op}{self.expr(node.operand)})"

    def _IfExp(self, node: ast.IfExp) -> str:
        test = node.test
        if isinstance(test, ast.Name) and _NAME.fullmatch(test.id) and test.id.startswith("m"):
            zero = "0.0" if self.real == "double" else "0.0f"
            c = f"({self.expr(test)} != {zero})"
        else:
            c = self.expr(test)
        # every operand is a primary (name, literal, call) or parenthesized: no precedence to guard
        return f"({c} ? {self.expr(node.body)} : {self.expr(node.orelse)})"

    def _Compare(self, node: ast.Compare) -> str:
        return f"({self.expr(node.left)} {_CMP[type(node.ops[0])]} {self.expr(node.comparators[0])})"

    def _BoolOp(self, node: ast.BoolOp) -> str:
        op = " && " if isinstance(node.op, ast.And) else " || "
        return "(" + op.join(self.expr(v) for v in node.values) + ")"

    def _Tuple(self, node: ast.Tuple) -> str:  # interp's tables (see the end of this module)
        return f"((const {self.real}[]){{" + ", ".join(self.expr(e) for e in node.elts) + "})"

    def _Call(self, node: ast.Call) -> str:
        name = node.func.id
        if name in CALLS:
            return CALLS[name](node, self)
        if name in _MATH[self.real]:
            return f"{_MATH[self.real][name]}({self.expr(node.args[0])})"
        raise ValueError(f"kernel statement {self.line!r}: no C form for the call {name}()")


# --- the table lookup interp(a, (x...), (y...)) of gflow.codegen.form ------------------------
# Its tables are C99 compound literals, `((const float[]){...})`, which an emitter may hoist into
# static arrays (gflow.deploy.emit does, for the AVR); gf_interp computes what numpy.interp and
# gflow.codegen.python_floats.interp compute: held at the ends, exact at the points, NaN in gives
# NaN out, between two points the same slope and operations.

def interp_helper(real: str = "double") -> str:
    """The C of gf_interp on real (static inline: a translation unit not using it carries nothing)."""
    return (f"static inline {real} gf_interp({real} v, const {real} *x, const {real} *y, int n) {{\n"
            "  if (v != v) return v;\n"
            "  if (v < x[0]) return y[0];\n"
            "  if (v >= x[n - 1]) return y[n - 1];\n"
            "  int lo = 0, hi = n - 1;  /* x[lo] <= v < x[hi] */\n"
            "  while (hi - lo > 1) { int mid = (lo + hi) / 2; if (x[mid] <= v) lo = mid; else hi = mid; }\n"
            "  if (x[lo] == v) return y[lo];\n"
            "  return (((y[hi] - y[lo]) / (x[hi] - x[lo])) * (v - x[lo])) + y[lo];\n"
            "}\n")


def interp_at_helper(real: str = "double") -> str:
    """The C of gf_interp_at and gf_interp_slopes on real: gf_interp on a table whose slopes were computed
    once (gf_interp_slopes: the same quotient gf_interp takes between x[lo] and x[lo + 1]) and which
    remembers the segment its last lookup ended in (seg), searching again only when v has left it: the
    same operations on the same operands as gf_interp, so the same value bit for bit, for a lookup
    that runs every tick on a slowly moving input (gflow.deploy: a sensor's calibration table)."""
    return (f"static inline void gf_interp_slopes(const {real} *x, const {real} *y, {real} *s, int n) {{\n"
            "  for (int i = 0; i + 1 < n; ++i) s[i] = (y[i + 1] - y[i]) / (x[i + 1] - x[i]);\n"
            "}\n"
            f"static inline {real} gf_interp_at({real} v, const {real} *x, const {real} *y, const {real} *s,\n"
            "                                  uint16_t *seg, int n) {\n"
            "  int lo = *seg;  /* x[lo] <= v < x[lo + 1] again, most ticks */\n"
            "  if (!(x[lo] <= v && v < x[lo + 1])) {\n"
            "    if (v != v) return v;\n"
            "    if (v < x[0]) return y[0];\n"
            "    if (v >= x[n - 1]) return y[n - 1];\n"
            "    int hi = n - 1;\n"
            "    lo = 0;\n"
            "    while (hi - lo > 1) { int mid = (lo + hi) / 2; if (x[mid] <= v) lo = mid; else hi = mid; }\n"
            "    *seg = (uint16_t)lo;\n"
            "  }\n"
            "  if (x[lo] == v) return y[lo];\n"
            "  return (s[lo] * (v - x[lo])) + y[lo];\n"
            "}\n")


def _interp(node: ast.Call, writer: "Writer") -> str:
    v, xs, ys = node.args
    return f"gf_interp({writer.expr(v)}, {writer.expr(xs)}, {writer.expr(ys)}, {len(xs.elts)})"


CALLS[INTERP] = _interp
