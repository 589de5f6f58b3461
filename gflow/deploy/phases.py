"""When each statement of the deployed tick runs: ahead of the tick, before the duties' write, after it.

The time from the ADC's sample to the PWM write is a delay in the loop (docs/deploy.md: on the
maglev rig each 0.1 ms of it costs overshoot), so the tick is ordered as generated controller
code orders it, and one step further:

- `gf_output` computes the duties' cone only: the statements the PWM duties depend on that read
  this tick's ADC counts (directly or through another such statement), in the order the blocks
  run; the firmware writes the duties as it returns.
- What the duties need that does not depend on the counts (the sources' time and values, a gain
  times a state) is computed ahead, by `gf_prepare` at the end of the previous tick's
  `gf_update`, when the states and the tick count have moved to this tick's; the host writing a
  parameter in between (`gf_param_changed`) makes the next `gf_output` compute it again first.
- `gf_update` computes the rest: the outputs no duty depends on (the logged signals only), the
  log, every state's next value, the tick count; then `gf_prepare` for the next tick.

The statements are the blocks' own and each still runs after every statement it reads: only
where it runs moves, so a tick computes exactly what it computed in one piece (gf_tick is
gf_output then gf_update, as before; tests/deploy/test_phases.py).
"""

from __future__ import annotations

import ast
import copy
import re
from dataclasses import dataclass, field

from ..codegen import c as c_renderer
from ..codegen.form import parse

_ASSIGN = re.compile(r"^\s*(\w+(?:\[\d+\])?) = (.*);$")
_NAME = re.compile(r"\b(?:s\d+_\d+|w\d+_\d+|n\d+|d\d+)\b")
_T = re.compile(r"\bt\b")
_INTERP = re.compile(r"gf_interp\(")
_TABLES = re.compile(r", (gf_table\d+), (gf_table\d+), (\d+)\)$")


@dataclass
class Stmt:
    """A C statement `target = expression;` of the tick, with the block it belongs to."""

    note: str         # the block's comment line
    line: str         # the statement, indented
    target: str
    reads: frozenset  # the temporaries and signals its expression reads
    counts: bool      # it reads the ADC counts itself
    kernel: str | None = None  # the kernel statement it renders (None: the firmware's glue)
    names: dict = field(default_factory=dict)  # its kernel names -> C names

    @classmethod
    def of(cls, note: str, line: str, kernel: str | None = None, names: dict | None = None) -> "Stmt":
        m = _ASSIGN.match(line)
        if not m:
            raise ValueError(f"not a statement of the tick: {line!r}")
        return cls(note, line, m.group(1), frozenset(_NAME.findall(m.group(2))), "adc[" in m.group(2), kernel,
                   dict(names or {}))


@dataclass
class Phases:
    """The output statements split by when they run (each list in the blocks' order)."""

    ahead: list[Stmt]    # gf_prepare: the duties need them, the counts do not reach them
    before: list[Stmt]   # gf_output: the duties' cone that the counts reach, the duties
    after: list[Stmt]    # gf_update's start: every other output


def split(stmts: list[Stmt], duties: list[Stmt]) -> Phases:
    """stmts: gf_output's statements in order; duties: the `pwm[k] = ...` statements (they end it).
    A statement before the write gives the largest parts of its expression that no count reaches
    to statements of their own, ahead (_hoist)."""
    by_target = {s.target: s for s in stmts}
    reached: set[str] = set()  # targets that the counts reach
    for s in stmts:
        if s.counts or any(r in reached for r in s.reads):
            reached.add(s.target)
    needed: set[str] = set()
    todo = [r for d in duties for r in d.reads]
    while todo:
        name = todo.pop()
        if name in needed or name not in by_target:
            continue
        needed.add(name)
        todo += list(by_target[name].reads)
    ahead = [s for s in stmts if s.target in needed and s.target not in reached]
    before = [s for s in stmts if s.target in needed and s.target in reached]
    after = [s for s in stmts if s.target not in needed]
    hoisted: list[Stmt] = []
    for k, st in enumerate(before):
        if st.kernel is not None:
            before[k] = _hoist(st, reached, hoisted)
    return Phases(ahead + hoisted, before + duties, after)


_NUMBER = (ast.BinOp, ast.UnaryOp, ast.Call, ast.IfExp)  # operations whose value is a number
HOISTED = 100  # the hoisted parts of a statement are w100, w101, ... of its block


def _hoist(st: Stmt, reached: set[str], hoisted: list[Stmt]) -> Stmt:
    """st with every largest part of its expression that no count reaches (an operation on
    parameters, states, t and values prepared ahead) computed ahead instead, in hoisted."""
    tree = copy.deepcopy(parse(st.kernel))  # parse's trees are shared (cached): this one is changed
    atom = st.names["w0"].split("_")[0][1:] if "w0" in st.names else None

    def free(node: ast.AST) -> bool:
        if isinstance(node, ast.Name):
            c = st.names.get(node.id, node.id)
            return "adc[" not in c and c not in reached
        kids = list(ast.iter_child_nodes(node))
        ok = [free(k) for k in kids]
        if all(ok):
            return True
        for kid, f in zip(kids, ok):
            if f and isinstance(kid, _NUMBER) and atom is not None:
                _take(kid)
        return False

    def _take(node: ast.AST) -> None:
        k = HOISTED + sum(1 for h in hoisted if h.target.startswith(f"w{atom}_"))
        name, cname = f"w{k}", f"w{atom}_{k}"
        names = {**st.names, name: cname}
        line = f"{name} = {ast.unparse(node)}"
        hoisted.append(Stmt.of(st.note, "  " + c_renderer.render(line, names, "float"), line, names))
        st.names[name] = cname
        new = ast.Name(id=name, ctx=ast.Load())
        for parent in ast.walk(tree):
            for fld, value in ast.iter_fields(parent):
                if value is node:
                    setattr(parent, fld, new)
                elif isinstance(value, list) and any(v is node for v in value):
                    setattr(parent, fld, [new if v is node else v for v in value])

    if free(tree.value):  # not for a statement before the write (it reads what the counts reach); kept whole
        return st
    kernel = ast.unparse(tree)
    if kernel == st.kernel:
        return st
    return Stmt.of(st.note, "  " + c_renderer.render(kernel, st.names, "float"), kernel, st.names)


def lines(stmts: list[Stmt]) -> list[str]:
    """The statements with their blocks' comments (one where the block changes)."""
    out, note = [], None
    for s in stmts:
        if s.note != note and s.note:
            out.append(s.note)
        note = s.note
        out.append(s.line)
    return out


def uses_t(body: list[str]) -> bool:
    return any(_T.search(line) for line in body if not line.lstrip().startswith("/*"))


def names(body: list[str]) -> set[str]:
    return {m for line in body for m in _NAME.findall(line)}


def remembered_lookups(body: list[str]) -> tuple[list[str], list[tuple[str, str, int, str]], int]:
    """Every gf_interp(v, gf_tableA, gf_tableB, n) on a table of two or more points as gf_interp_at
    with the pair's slopes and a segment of its own, gf_seg[k]: (the body, [(x table, y table, n,
    slopes name)], the number of segments). The slopes are computed once (gf_reset), a segment
    kept from one tick to the next."""
    pairs: dict[tuple[str, str, int], str] = {}
    sites = 0
    out = []
    for line in body:
        pos = 0
        while (m := _INTERP.search(line, pos)) is not None:
            end, depth = m.end(), 1
            while depth:
                depth += {"(": 1, ")": -1}.get(line[end], 0)
                end += 1
            call = line[m.start():end]
            t = _TABLES.search(call)
            if t is None or int(t.group(3)) < 2:
                pos = end
                continue
            key = (t.group(1), t.group(2), int(t.group(3)))
            slopes = pairs.setdefault(key, f"gf_slope{len(pairs)}")
            new = (f"gf_interp_at({call[len('gf_interp('):t.start()]}, {key[0]}, {key[1]}, {slopes}, "
                   f"&gf_seg[{sites}], {key[2]})")
            sites += 1
            line = line[:m.start()] + new + line[end:]
            pos = m.start() + len(new)
        out.append(line)
    return out, [(x, y, n, s) for (x, y, n), s in pairs.items()], sites
