"""Sweep targets: which parameter (or element of one) a sweep's key `block.param[i][j]` names."""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from .check import CheckedDiagram
from .errors import UsageError, did_you_mean
from .params import COMPLEX_VECTOR, FLOAT, INT, MATRIX, OPT_FLOAT, OPT_INT, OPT_MATRIX, OPT_VECTOR, VECTOR
from .resolve import resolve_spec

SCALAR_TYPES = (FLOAT, INT, OPT_FLOAT, OPT_INT)
VECTOR_TYPES = (VECTOR, OPT_VECTOR, COMPLEX_VECTOR)
MATRIX_TYPES = (MATRIX, OPT_MATRIX)


@dataclass(frozen=True)
class Target:
    """One swept parameter as written ('beam.den[2]', 'ss.a[1][0]'): the atom, the parameter, the element.

    index: None (the whole parameter), an int (an element of a list) or (row, column) of a matrix.
    """

    key: str
    atom: int
    block: str
    param: str
    index: int | tuple[int, int] | None = None


# BLOCK.PARAM, then [i] for a list's element or [i][j] / [i, j] for a matrix's
_KEY = re.compile(r"(?P<block>[^\s\[\]=]+)\.(?P<param>[A-Za-z_]\w*)"
                  r"(?:\[\s*(?P<i>-?\d+)\s*(?:\]\s*\[|,)\s*(?P<j>-?\d+)\s*\]|\[\s*(?P<index>-?\d+)\s*\])?")


def declared_values(checked: CheckedDiagram, atom: int) -> dict[str, Any]:
    """A block's declared parameters, converted from its entry as the checker did (before prepare)."""
    a = checked.atoms[atom]
    return resolve_spec(a.spec, type(a.info.block), upto="convert").params.as_dict()


def resolve_targets(checked: CheckedDiagram, keys) -> list[Target]:
    """The block, parameter and element each key names; a UsageError lists every mistake at once."""
    names = {a.info.name: i for i, a in enumerate(checked.atoms)}
    out, problems = [], []
    for key in keys:
        m = _KEY.fullmatch(key.strip())
        if not m:
            problems.append(f"'{key}' is not BLOCK.PARAM, BLOCK.PARAM[INDEX] or BLOCK.PARAM[ROW][COLUMN]\n"
                            "  fix: e.g. pid.kp, beam.den[2] or plant.a[1][0]")
            continue
        block, param = m["block"], m["param"]
        if block not in names:
            hint = did_you_mean(block, names)
            problems.append(f"'{key}': the diagram has no block '{block}'\n  fix: "
                            + (hint or "blocks: " + ", ".join(names)))
            continue
        i = names[block]
        cls = type(checked.atoms[i].info.block)
        decl = cls.param(param)
        if decl is None:
            declared = [p.name for p in cls.params]
            hint = did_you_mean(param, declared)
            problems.append(f"'{key}': {cls.type_name} has no parameter '{param}'\n  fix: "
                            + (hint or "its parameters: " + ", ".join(declared)))
            continue
        index = None if m["index"] is None else int(m["index"])
        if m["i"] is not None:
            cell = _matrix_cell(key, block, param, decl, declared_values(checked, i)[param], int(m["i"]), int(m["j"]))
            if isinstance(cell, str):
                problems.append(cell)
            else:
                out.append(Target(key.strip(), i, block, param, cell))
            continue
        if index is None and decl.type not in SCALAR_TYPES + VECTOR_TYPES:
            hint = (f"an element of the matrix: {block}.{param}[row][column]" if decl.type in MATRIX_TYPES
                    else "an element of a list: name[index]")
            problems.append(f"'{key}': '{param}' is {decl.type.name}; a sweep sets numbers\n"
                            f"  fix: sweep a numeric parameter, or {hint}")
            continue
        if index is not None:
            base = declared_values(checked, i)[param]
            if decl.type not in VECTOR_TYPES or base is None:
                problems.append(f"'{key}': '{param}' is {decl.type.name}, not a list: it has no element "
                                f"[{index}]\n  fix: write {block}.{param} without an index")
                continue
            if not -len(base) <= index < len(base):
                problems.append(f"'{key}': '{param}' has {len(base)} element{'s' if len(base) != 1 else ''} "
                                f"({decl.type.show(base)}), so no [{index}]\n"
                                f"  fix: an index from 0 to {len(base) - 1}")
                continue
            index %= len(base)
        out.append(Target(key.strip(), i, block, param, index))
    keys_seen = [t.key for t in out]
    for k in sorted({k for k in keys_seen if keys_seen.count(k) > 1}):
        problems.append(f"'{k}' is swept twice\n  fix: give each parameter one --grid or --random")
    if problems:
        raise UsageError("error: " + "\nerror: ".join(problems))
    return out


def _matrix_cell(key: str, block: str, param: str, decl, base, row: int, col: int) -> tuple[int, int] | str:
    """(row, column) of a matrix parameter's element, counted from 0 (negative: from the end), or what is wrong."""
    if decl.type not in MATRIX_TYPES or base is None:
        return (f"'{key}': '{param}' is {decl.type.name}, not a matrix: it has no element [{row}][{col}]\n"
                f"  fix: write {block}.{param}" + ("[index]" if decl.type in VECTOR_TYPES else "") + " instead")
    shape = np.shape(base)
    if not (-shape[0] <= row < shape[0] and -shape[1] <= col < shape[1]):
        return (f"'{key}': '{param}' is {shape[0]}x{shape[1]}, so it has no element [{row}][{col}]\n"
                f"  fix: a row from 0 to {shape[0] - 1} and a column from 0 to {shape[1] - 1}")
    return row % shape[0], col % shape[1]


# --- one variant's blocks, prepared --------------------------------------------------------
