"""The C of a compiled system's hot functions, written from the plan's walk and the blocks' kernels.

`native_source(system)` reads the walk the Python Generator reads (gflow.codegen.walk: the
same blocks, held or computed, in the plan's order) and renders each kernel statement with
gflow.codegen.c under the Generator's own names (s<n> signals, q<k> states, d<k> derivatives,
w<i>_<k> temporaries, M[k] modes, nm<k> new modes), so the C computes what the Python does,
statement for statement. It returns a NativeSource, or a Refusal when a function needs a
block without a C form (a method call: no kernel, a sampled or MAJOR state, a vector signal;
or a kernel statement c.py cannot write), naming every such block and why.

The C is one translation unit: c.prelude("double"), then three static functions, to which the
integration loop (gflow.native's loop) is appended:

    static void gf_rhs(double t, const double *x, double *dx, const double *H, const double *M, const double *LA);
    static void gf_signals(double t, const double *x, double *row, const double *H, const double *M, const double *LA);
    static int  gf_mode_check(double t, const double *x, const double *H, const double *M, const double *LA);

x: the continuous state (n_x doubles, system.x0's order); dx: its derivative (n_x); H: the
held discrete outputs (n_h, system.H's order: the Python list, as the hits leave it); M: the
modes (n_m, system.M); LA: one variant's swept values (n_la; a batch's kernels read LA[k],
the loop passes LA + v * n_la; NULL for a single run, whose kernels read none); row: the
logged signals (n_log, in log_names' order, system.log_names). gf_mode_check returns 1 when a
mode decided at (t, x) differs from M (Python's mode_check), 0 otherwise; it sets nothing
(mode_update stays in Python, where the hybrid semantics are). For a batch (a system compiled
with fused=False) every pointer is one variant's: its x, H and M, and its row of LA
(NativeSource.la, shape (variants, n_la)). The held outputs are written by Python's sample
hits, never by these functions.

NativeSource: c_source, n_x, n_h, n_m, n_la, n_log, log_names, la (None for a single run).
Refusal: blocks, a tuple of (block name, type name, why); false as a truth value, and its str
is the one line a run prints when it falls back to Python.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from ..codegen import c
from ..codegen.walk import Step

SIGNATURES = {
    "rhs": "static void gf_rhs(double t, const double *x, double *dx, const double *H, const double *M, "
           "const double *LA)",
    "signals": "static void gf_signals(double t, const double *x, double *row, const double *H, const double *M, "
               "const double *LA)",
    "modes": "static int gf_mode_check(double t, const double *x, const double *H, const double *M, "
             "const double *LA)",
}
_Q = re.compile(r"\bq(\d+)\b")
_TARGET = re.compile(r"([A-Za-z_]\w*) = ")  # a statement assigning a local (not dx[k], row[k])


@dataclass(frozen=True)
class NativeSource:
    """The C of a system's gf_rhs, gf_signals and gf_mode_check, and the sizes of their arrays."""

    c_source: str
    n_x: int          # continuous states: x and dx
    n_h: int          # held discrete outputs: H
    n_m: int          # modes: M
    n_la: int         # swept values per variant: LA (0 for a single run)
    n_log: int        # logged signals: row
    log_names: tuple[str, ...]
    la: np.ndarray | None = field(default=None, compare=False)  # a batch: (variants, n_la), row v is variant v's LA


@dataclass(frozen=True)
class Refusal:
    """No C form: the blocks (name, type, why) a function needs that the C cannot compute."""

    blocks: tuple[tuple[str, str, str], ...]

    def __bool__(self) -> bool:  # `if not native_source(s)` reads as "no C form"
        return False

    def __str__(self) -> str:
        return "no C form: " + "; ".join(f"block '{n}' ({t}): {why}" for n, t, why in self.blocks)


def native_source(system) -> NativeSource | Refusal:
    """The C of system's rhs, signals and mode check (see the module docstring), or the Refusal
    naming the blocks without a C form. system: a CompiledSystem, a single run's or a batch's."""
    gen = system.generator
    plan = gen.plan
    refused: dict[int, str] = {}
    parts = [c.prelude("double")]
    for function in ("rhs", "signals", "modes"):
        body = _body(system, function, refused)
        parts.append(_function(function, body))
    if refused:
        atoms = gen.atoms
        return Refusal(tuple((atoms[i].info.name, atoms[i].info.block.type_name, why)
                             for i, why in sorted(refused.items())))
    table = system.namespace.get("LA") if gen.batch else None
    la = np.array([np.asarray(v, float) for v in table]).T.copy() if table else None
    return NativeSource(c_source="\n".join(parts), n_x=plan.n_x, n_h=len(gen.held_index), n_m=plan.n_m,
                        n_la=len(table) if table else 0, n_log=len(system.log_names),
                        log_names=tuple(system.log_names), la=la)


def _body(system, function: str, refused: dict[int, str]) -> list[str]:
    """The C statements of one function's walk; blocks without a C form go to refused (block -> why)."""
    gen = system.generator
    lines: list[str] = []
    for step in gen.steps(function):
        why = _no_c_form(system, step)
        if why:
            refused.setdefault(step.block, why)
            continue
        i = step.block
        if step.how == "held":
            outs = range(len(gen.atoms[i].info.outputs))
            lines += [f"{gen.sig(i, j)} = H[{gen.held_index[(i, j)]}];  /* held: {_comment(gen.atoms[i].info.name)} */"
                      for j in outs]
            continue
        names = gen.kernel_names(i)
        try:
            lines += [f"{c.render(line, names)}  /* K{i} {step.role} */" for line in getattr(gen.kernels[i], step.role)]
        except ValueError as e:  # a construct c.py does not write, or a name the block lacks
            refused.setdefault(i, f"its kernel has no C form ({e})")
    if function == "rhs":
        lines += [f"dx[{k}] = d{k};" for k in range(gen.plan.n_x)]
    elif function == "signals":
        sig_of = gen.plan.checked.signals
        lines += [f"row[{k}] = {gen.sig(*sig_of[n])};" for k, n in enumerate(gen.plan.checked.log)]
    else:
        for i in sorted(gen.plan.m_slices):
            a, b = gen.plan.m_slices[i]
            lines += [f"if (nm{k} != M[{k}]) return 1;" for k in range(a, b)]
        lines.append("return 0;")
    return lines


def _no_c_form(system, step: Step) -> str | None:
    """Why step has no C form, or None."""
    if step.how in ("held", "kernel"):
        return None
    if step.how == "solve":  # gflow.algebraic: the loop's Newton solve is Python's
        return "it opens an algebraic loop (solved by Newton's method, in Python)"
    if step.how != "call":
        return f"a step the C backend does not know ({step.how})"
    gen, i = system.generator, step.block
    if i in gen.plan.z_slices:
        return "its state is sampled or MAJOR (its method updates Z)"
    if _vector(system, i, set()):
        return "a vector signal (a kernel computes one number per signal)"
    if gen.batch:
        return f"no kernel for these parameters across the variants: its {step.role} method is called"
    return f"no kernel: its {step.role} method is called"


def _vector(system, i: int, seen: set[int]) -> bool:
    """Whether block i carries or is fed a vector signal (as compile.block_kernels decides)."""
    if i in seen:
        return False
    seen.add(i)
    atom = system.generator.atoms[i]
    if atom.info.block.vector_valued(system.namespace.get(f"P{i}", atom.info.params)):
        return True
    return any(d is not None and _vector(system, d[0], seen) for d in atom.drivers)


def _function(function: str, body: list[str]) -> str:
    """The static function: the locals its statements assign declared, x unpacked into q<k>, the body."""
    used_q = sorted({int(k) for line in body for k in _Q.findall(line)})
    head = ["const double " + ", ".join(f"q{k} = x[{k}]" for k in used_q) + ";"] if used_q else []
    local = list(dict.fromkeys(m.group(1) for m in map(_TARGET.match, body) if m))
    if local:
        head.append("double " + ", ".join(local) + ";")
    text = "\n".join(head + body)
    unused = [a for a in ("t", "x", "H", "M", "LA") if not re.search(rf"\b{a}\b", text)]
    if unused:  # said so, for a CC that warns (-Wextra)
        head.append(" ".join(f"(void){a};" for a in unused))
    return SIGNATURES[function] + "\n{\n" + "".join(f"    {line}\n" for line in head + body) + "}\n"


def _comment(text: str) -> str:
    """text safe inside a C comment (a block's name is the user's)."""
    return text.replace("*/", "* /")
