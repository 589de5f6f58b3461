"""The numpy renderer: kernel statements rewritten to compute element-wise on arrays.

`a if c else b` becomes where(c, a, b) (a plain conditional when nothing is an array; kept
as it stands when c reads only t and literals), `and`, `or` and `not` become &, | and
logical_not, sin/cos/abs numpy's ufuncs; the clip idiom

`lo if v < lo else hi if v > hi else v` becomes clip(v, lo, hi), one call of
gflow.numeric.clip (the same comparisons, NaN passing through). Arithmetic and single
comparisons are already element-wise. The result runs a batch of variants (rows of arrays)
and a block's derived methods (gflow.codegen.derive) on floats, arrays or vectors alike.
"""

from __future__ import annotations

import ast
import copy
from functools import lru_cache

import numpy as np

from ..numeric import clip
from .form import parse, rename


def where(c, a, b):
    """a where c else b: numpy's where for arrays, a plain conditional for one number."""
    if c.__class__ is np.ndarray or a.__class__ is np.ndarray or b.__class__ is np.ndarray:
        return np.where(c, a, b)
    return a if c else b


@lru_cache(maxsize=256)
def _points(values: tuple) -> np.ndarray:
    return np.array(values, dtype=float)


def interp(v, xs: tuple, ys: tuple):
    """The form's table lookup: numpy.interp (held at the ends, NaN in gives NaN out)."""
    out = np.interp(v, _points(xs), _points(ys))
    return out if out.__class__ is np.ndarray and out.ndim else float(out)


NAMESPACE = {"where": where, "interp": interp, "clip": clip, "logical_not": np.logical_not, "sin": np.sin,
             "cos": np.cos, "abs": np.abs, "floor": np.floor, "INF": np.inf, "NAN": np.nan}


def _call(name: str, *args: ast.expr) -> ast.Call:
    return ast.Call(func=ast.Name(id=name, ctx=ast.Load()), args=list(args), keywords=[])


def _same(a: ast.AST, b: ast.AST) -> bool:
    return ast.dump(a) == ast.dump(b)


def _of_time(node: ast.AST) -> bool:
    """A test of t and literals only (`t >= 1.0`): one Python bool, whatever the variants."""
    return all(n.id in ("t", "INF", "NAN") for n in ast.walk(node) if isinstance(n, ast.Name)) and \
        not any(isinstance(n, ast.Subscript) for n in ast.walk(node))


def _simple(node: ast.AST) -> bool:
    """A name, a literal or LA[k]: evaluating it twice is free and has no effect."""
    return isinstance(node, (ast.Name, ast.Constant, ast.Subscript)) or (
        isinstance(node, ast.UnaryOp) and isinstance(node.operand, (ast.Name, ast.Constant)))


def _clip(node: ast.IfExp):
    """(v, lo, hi) when node is `lo if v < lo else hi if v > hi else v`, else None."""
    inner, test = node.orelse, node.test
    if not (isinstance(test, ast.Compare) and isinstance(test.ops[0], ast.Lt) and isinstance(inner, ast.IfExp)):
        return None
    v, lo = test.left, test.comparators[0]
    t2 = inner.test
    if not (isinstance(t2, ast.Compare) and isinstance(t2.ops[0], ast.Gt)):
        return None
    hi = t2.comparators[0]
    if not (isinstance(v, ast.Name) and _simple(lo) and _simple(hi) and _same(node.body, lo)
            and _same(t2.left, v) and _same(inner.body, hi) and _same(inner.orelse, v)):
        return None
    return v, lo, hi


class _Rewrite(ast.NodeTransformer):
    def visit_IfExp(self, node: ast.IfExp):
        found = _clip(node)
        if found:
            return _call("clip", *(self.visit(n) for n in found))
        self.generic_visit(node)
        if _of_time(node.test):  # one truth value for every variant: the conditional as it stands
            return node
        return _call("where", node.test, node.body, node.orelse)

    def visit_BoolOp(self, node: ast.BoolOp):
        self.generic_visit(node)
        op = ast.BitAnd() if isinstance(node.op, ast.And) else ast.BitOr()
        out = node.values[0]
        for v in node.values[1:]:
            out = ast.BinOp(left=out, op=op, right=v)
        return out

    def visit_UnaryOp(self, node: ast.UnaryOp):
        self.generic_visit(node)
        if isinstance(node.op, ast.Not):
            return _call("logical_not", node.operand)
        return node


@lru_cache(maxsize=4096)
def rewrite(line: str) -> str:
    """The statement rewritten for arrays, under the kernel names it was written with."""
    stmt = _Rewrite().visit(copy.deepcopy(parse(line)))  # parse's tree is shared
    return ast.unparse(ast.fix_missing_locations(stmt))


def render(line: str, names: dict[str, str]) -> str:
    """The statement rewritten for arrays, with its kernel names replaced by names."""
    return rename(rewrite(line), names)
