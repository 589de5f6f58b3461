"""The expression form of block kernels: straight-line assignments in a checked subset of Python.

A kernel statement assigns one expression to one name. Its names: `t` (time), `u0, u1, ...`
(inputs), `x0, ...` (the block's state), `y0, ...` (outputs, assigned by the output
statements), `dx0, ...` (derivatives, assigned by the derivative statements), `w0, ...`
(temporaries), `m0, ...` (modes held over the step), `nm0, ...` (the modes from here on,
assigned by the modes statements), `zn0, ...` (a discrete state's next value, assigned by the
update statements), `INF`, `NAN`, and `LA[k]` (a batch's per-variant value k).
Its expressions are typed numbers or truth values:

- numbers: literals, names, `+ - *` of numbers, `/` by a non-zero literal, unary minus,
  `a if c else b` (c a truth value, or a mode name: true when not 0), the calls of
  FUNCTIONS (sin, cos, abs, floor), and the table lookup `interp(a, (x0, x1, ...), (y0, y1, ...))`
  (two tuples of numeric literals of one length, at least 2, x strictly increasing: linear
  between the points, held at the end values outside them, NaN in gives NaN out, as
  numpy.interp);
- truth values: one comparison of two numbers (`a < b`; no chains), `==`/`!=` of two truth
  values (an exclusive or), `and`/`or` of truth values, `not`.

Nothing else (no `**`, no division by a signal, no other call): every construct has one meaning
on floats, on numpy arrays and in C, and none raises on floats where numpy returns inf or nan.
NaN propagates as IEEE comparisons say (false): write `a if a > b else b` in the order that
keeps a NaN input.

The update statements of a block with discrete state (sampled) assign the next state `zn0,
zn1, ...` from t, u<k> and x<k> (x: the state before the update, as the block's methods see
it). They run after the block's output statements at the same (t, x, u) and may read what
those assigned (their temporaries w<k> and outputs y<k>), so a value the output and the next
state share is written once; they assign only zn<k> and w<k> and read no derivative or mode
name. A block without direct feedthrough has output statements that read no input: its update
computes what it needs from u itself.
"""

from __future__ import annotations

import ast
import math
import re
from dataclasses import dataclass
from functools import lru_cache

NAME = re.compile(r"\b(dx|nm|zn|u|x|y|w|m)(\d+)\b")
CONSTANTS = ("INF", "NAN")
FUNCTIONS = ("sin", "cos", "abs", "floor")
TABLE = "LA"  # a batch's per-variant values: LA[k]
INTERP = "interp"  # the table lookup interp(a, (x...), (y...))
_KERNEL_NAME = re.compile(r"(dx|nm|zn|u|x|y|w|m)\d+|t")
_UPDATE_TARGET = re.compile(r"(zn|w)\d+")
_NOT_IN_UPDATE = re.compile(r"\b(dx|nm|m)\d+\b")
_ARITH = (ast.Add, ast.Sub, ast.Mult, ast.Div)
_COMPARE = (ast.Lt, ast.LtE, ast.Gt, ast.GtE, ast.Eq, ast.NotEq)


@dataclass(frozen=True)
class Kernel:
    """A block's statements: its outputs, for continuous blocks its derivatives, its modes, and for
    blocks with discrete state the update (zn<k>: the next state, after the output statements)."""

    output: tuple[str, ...] = ()
    derivative: tuple[str, ...] = ()
    modes: tuple[str, ...] = ()  # blocks with modes: nm0.. from u, x (as Block.modes)
    update: tuple[str, ...] = ()  # blocks with discrete state: zn0.. from t, u, x and the output's w, y

    def statements(self) -> tuple[str, ...]:
        return self.output + self.derivative + self.modes + self.update

    def next_state_as_dx(self) -> "Kernel":
        """The output, and the update as `dx<k>` statements (the deployed model's Part: x<k> at the next
        tick, run after the output): zn<k> renamed dx<k>, which update statements never read."""
        return Kernel(output=self.output,
                      derivative=tuple(re.sub(r"\bzn(\d+)\b", r"dx\1", s) for s in self.update))


class NotScalar(Exception):
    """A parameter is not one number (a batch of variants): the block runs through its methods."""


class FormError(ValueError):
    """A kernel statement outside the expression form; the message names the construct."""


@lru_cache(maxsize=4096)
def parse(line: str) -> ast.Assign:
    """The checked statement `name = expression` (FormError says what is outside the form)."""
    try:
        tree = ast.parse(line, mode="exec")
    except SyntaxError as e:
        raise FormError(f"kernel statement {line!r} is not Python: {e.msg}") from None
    if len(tree.body) != 1 or not isinstance(tree.body[0], ast.Assign):
        raise FormError(f"kernel statement {line!r} is not one assignment")
    stmt = tree.body[0]
    if len(stmt.targets) != 1 or not isinstance(stmt.targets[0], ast.Name) \
            or not _KERNEL_NAME.fullmatch(stmt.targets[0].id) or stmt.targets[0].id == "t":
        raise FormError(f"kernel statement {line!r} must assign one kernel name (y0, dx0, w0, nm0, ...)")
    if _kind(stmt.value, line) != "number":
        raise FormError(f"kernel statement {line!r} assigns a truth value: write `1.0 if ... else 0.0`")
    return stmt


def _kind(node: ast.AST, line: str) -> str:
    """'number' or 'truth' for an expression of the form; FormError for anything else."""
    def bad(what: str):
        raise FormError(f"kernel statement {line!r}: {what} ({ast.unparse(node)!r}) is outside the kernel form")

    if isinstance(node, ast.Constant):
        if isinstance(node.value, bool):
            return "truth"
        if isinstance(node.value, (int, float)):
            return "number"
        bad("a constant that is not a number")
    if isinstance(node, ast.Name):
        if _KERNEL_NAME.fullmatch(node.id) or node.id in CONSTANTS:
            return "number"
        bad(f"the name {node.id!r}")
    if isinstance(node, ast.Subscript):
        if isinstance(node.value, ast.Name) and node.value.id == TABLE and isinstance(node.slice, ast.Constant) \
                and type(node.slice.value) is int:
            return "number"
        bad("a subscript other than LA[k]")
    if isinstance(node, ast.BinOp):
        if not isinstance(node.op, _ARITH):
            bad("an operator other than + - * /")
        if isinstance(node.op, ast.Div) and not (isinstance(node.right, ast.Constant)
                                                 and isinstance(node.right.value, (int, float))
                                                 and node.right.value != 0):
            bad("a division by something other than a non-zero literal")
        _number(node.left, line)
        _number(node.right, line)
        return "number"
    if isinstance(node, ast.UnaryOp):
        if isinstance(node.op, ast.Not):
            _truth(node.operand, line)
            return "truth"
        if isinstance(node.op, (ast.USub, ast.UAdd)):
            _number(node.operand, line)
            return "number"
        bad("the operator ~")
    if isinstance(node, ast.IfExp):
        if not (isinstance(node.test, ast.Name) and node.test.id.startswith("m")):
            _truth(node.test, line)
        _number(node.body, line)
        _number(node.orelse, line)
        return "number"
    if isinstance(node, ast.Compare):
        if len(node.ops) != 1 or not isinstance(node.ops[0], _COMPARE):
            bad("a chained comparison")
        left, right = _kind(node.left, line), _kind(node.comparators[0], line)
        if left != right or (left == "truth" and not isinstance(node.ops[0], (ast.Eq, ast.NotEq))):
            bad("a comparison of a number with a truth value, or an ordering of truth values")
        return "truth"
    if isinstance(node, ast.BoolOp):
        for v in node.values:
            _truth(v, line)
        return "truth"
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == INTERP:
        _interp(node, line)
        return "number"
    if isinstance(node, ast.Call):
        if not (isinstance(node.func, ast.Name) and node.func.id in FUNCTIONS) or node.keywords \
                or len(node.args) != 1:
            bad("a call other than sin(a), cos(a), abs(a), floor(a), interp(a, (x...), (y...))")
        _number(node.args[0], line)
        return "number"
    bad("an expression")


def _literal(node: ast.AST) -> float | None:
    """The value of a numeric literal (a number, or a negated one), else None."""
    neg = isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd))
    v = node.operand if neg else node
    if not (isinstance(v, ast.Constant) and isinstance(v.value, (int, float)) and not isinstance(v.value, bool)):
        return None
    return -float(v.value) if neg and isinstance(node.op, ast.USub) else float(v.value)


def table_of(node: ast.AST) -> tuple[float, ...] | None:
    """The numbers of a tuple of numeric literals, else None."""
    if not isinstance(node, ast.Tuple):
        return None
    vals = [_literal(e) for e in node.elts]
    return None if any(v is None for v in vals) else tuple(vals)


def _interp(node: ast.Call, line: str) -> None:
    """interp(a, (x...), (y...)): a number, two tuples of finite numeric literals of one length (>= 2),
    x strictly increasing."""
    def bad(what: str):
        raise FormError(f"kernel statement {line!r}: {what} in {ast.unparse(node)!r}")

    if node.keywords or len(node.args) != 3:
        bad("interp takes three arguments: a number, the x tuple and the y tuple")
    _number(node.args[0], line)
    xs, ys = table_of(node.args[1]), table_of(node.args[2])
    if xs is None or ys is None:
        bad("interp's tables must be tuples of numeric literals")
    if len(xs) != len(ys) or len(xs) < 2:
        bad("interp's x and y tuples must have one length, at least 2")
    if not all(math.isfinite(v) for v in xs + ys):
        bad("interp's tables must be finite")
    if not all(a < b for a, b in zip(xs, xs[1:])):
        bad("interp's x must be strictly increasing")


def interp_text(a: str, xs, ys) -> str:
    """The kernel expression interp(a, (x...), (y...)) of a table of numbers (each exactly, as repr)."""
    def tup(vs) -> str:
        try:
            return "(" + ", ".join(repr(float(v)) for v in vs) + ")"
        except (TypeError, ValueError):  # a table of one value per variant: the block runs its methods
            raise NotScalar(repr(vs)) from None
    return f"{INTERP}({a}, {tup(xs)}, {tup(ys)})"


def _number(node: ast.AST, line: str) -> None:
    if _kind(node, line) != "number":
        raise FormError(f"kernel statement {line!r}: {ast.unparse(node)!r} is a truth value where a number is "
                        "needed (write `1.0 if ... else 0.0`)")


def _truth(node: ast.AST, line: str) -> None:
    if _kind(node, line) != "truth":
        raise FormError(f"kernel statement {line!r}: {ast.unparse(node)!r} is a number where a truth value is "
                        "needed (compare it: `... != 0.0`)")


def check(kernel: Kernel) -> Kernel:
    """The kernel, every statement of it checked (FormError on the first outside the form)."""
    for line in kernel.statements():
        parse(line)
    for line in kernel.update:
        target = parse(line).targets[0].id
        if not _UPDATE_TARGET.fullmatch(target):
            raise FormError(f"update statement {line!r} must assign the next state zn<k> or a temporary w<k>")
        read = _NOT_IN_UPDATE.search(line.split("=", 1)[1])
        if read:
            raise FormError(f"update statement {line!r} reads {read.group(0)!r}: an update reads t, u, x, "
                            "and the output's w and y")
    for line in kernel.output + kernel.derivative + kernel.modes:
        if parse(line).targets[0].id.startswith("zn"):
            raise FormError(f"kernel statement {line!r} assigns a next state outside the update statements")
    return kernel


def names_read(lines) -> set[str]:
    """The kernel names the statements read or assign (u0, x1, m0, ...)."""
    return {m.group(0) for line in lines for m in NAME.finditer(line)}


def rename(line: str, names: dict[str, str]) -> str:
    """The statement's text with its kernel names replaced (names maps 'u0' -> 's3', ...)."""
    def sub(m: re.Match) -> str:
        key = m.group(0)
        try:
            return names[key]
        except KeyError:
            raise ValueError(f"kernel statement uses '{key}', which this block does not have: {line!r}") from None
    return NAME.sub(sub, line)
