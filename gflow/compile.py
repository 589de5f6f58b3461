"""The hot path, compiled once from an ExecutionPlan into straight-line Python functions.

Each generated function is a fixed sequence of calls to the blocks' pure methods, with
signals in local variables: no dict lookups, graph walks or per-block objects per step.
The code is generated from the plan's indices only (never from diagram text), so nothing a
user writes is executed. States may carry a trailing batch axis: x has shape (n_x,) or
(n_x, n_variants), and every block method is written with numpy broadcasting.

A single run (fused=True, the default) is compiled with the blocks' kernels (gflow/kernel.py):
a block that has one contributes its arithmetic on floats in place of the calls, the state
arrives unpacked into floats q0, q1, ... and the derivatives leave as one array. A batch
(fused=False) calls every block's methods, which broadcast over the variants.
"""

from __future__ import annotations

import ast
import math
import re
from contextlib import nullcontext
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .block import MAJOR, Params
from .kernel import HELPERS, Kernel, NotScalar, array_literals, rename
from .plan import ExecutionPlan


@dataclass
class CompiledSystem:
    plan: ExecutionPlan
    rhs: Callable            # (t, x) -> dx, discrete outputs held
    signals: Callable        # (t, x) -> tuple of logged signals, discrete outputs held
    major_update: Callable   # (t, x) -> None: update MAJOR blocks after an accepted step
    init: Callable           # (t, x) -> tuple: all discrete outputs computed, nothing updated
    Z: np.ndarray            # discrete states (updated in place)
    H: list                  # held discrete outputs
    x0: np.ndarray
    log_names: list[str]
    source: dict[str, str]   # generated code, for `gflow check --plan --code` and debugging
    _hits: dict
    _namespace: dict
    M: np.ndarray = None                 # modes of continuous blocks (held over each step)
    mode_update: Callable | None = None  # (t, x) -> bool: modes set after an accepted step; True if one changed
    mode_check: Callable | None = None   # (t, x) -> bool: whether a mode would change at (t, x); sets nothing

    def hit(self, rates: frozenset) -> Callable:
        """(t, x) -> logged tuple: outputs with fresh values for blocks of these rates, then updates."""
        fn = self._hits.get(rates)
        if fn is None:
            fn = self._hits[rates] = _build_hit(self, rates)
        return fn

    def float_step(self, tab, rtol: float, atol: float) -> Callable | None:
        """step(t, x, h, k1, t_cap) -> (x_new, stages, err) of an explicit tableau in floats (solvers'
        float_stepper_source on this system's rhs_floats), or None where it does not apply: a batch,
        no continuous state or too many, a method that is not a tableau, atol 0 (a division by 0)."""
        from .solvers import ButcherTableau, float_stepper_source
        F = self._namespace.get("rhs_floats")
        if F is None or not isinstance(tab, ButcherTableau) or (tab.adaptive and not atol > 0):
            return None
        key = ("float_step", tab.name, rtol, atol)
        fn = self._hits.get(key)
        if fn is None:
            code = float_stepper_source(tab, self.plan.n_x, rtol, atol)
            name = f"step_{tab.name}"
            self.source[name] = code
            ns = {"F": F, "array": np.array, "sqrt": math.sqrt}
            exec(compile(code, f"<gflow plan: {name}>", "exec"), ns)
            fn = self._hits[key] = ns["step"]
        return fn

    def reset(self, batch: int | None = None) -> np.ndarray:
        """Fresh discrete states and held values; returns a fresh copy of x0."""
        z0 = _initial_z(self.plan)
        if batch is not None:
            z0 = np.repeat(z0[:, None], batch, axis=1)
            x0 = np.repeat(self.x0[:, None], batch, axis=1)
        else:
            x0 = self.x0.copy()
        self.Z = self._namespace["Z"] = z0
        m0 = _initial_m(self.plan)
        self.M = self._namespace["M"] = m0 if batch is None else np.repeat(m0[:, None], batch, axis=1)
        for k in range(len(self.H)):
            self.H[k] = 0.0
        return x0


def _initial_z(plan: ExecutionPlan) -> np.ndarray:
    z0 = np.zeros(plan.n_z)
    for i, (a, b) in plan.z_slices.items():
        z0[a:b] = plan.checked.atoms[i].info.x0
    return z0


def _initial_m(plan: ExecutionPlan) -> np.ndarray:
    m0 = np.zeros(plan.n_m)
    for i, (a, b) in plan.m_slices.items():
        m0[a:b] = plan.checked.atoms[i].info.m0
    return m0


def _initial_x(plan: ExecutionPlan) -> np.ndarray:
    x0 = np.zeros(plan.n_x)
    for i, (a, b) in plan.x_slices.items():
        x0[a:b] = plan.checked.atoms[i].info.x0
    return x0


class _Gen:
    """Emits the code of one evaluation mode of the plan."""

    def __init__(self, plan: ExecutionPlan, held_index: dict, kernels: dict[int, Kernel] | None = None,
                 rows: bool = False):
        self.plan = plan
        self.atoms = plan.checked.atoms
        self.held_index = held_index
        self.kernels = kernels or {}
        self.rows = rows  # a batch: kernels read the state as rows of arrays (see _function)

    def kernel_names(self, i: int) -> dict[str, str]:
        """Block i's kernel names -> the generated function's locals."""
        info = self.atoms[i].info
        names = {f"u{k}": self.sig(*d) for k, d in enumerate(self.atoms[i].drivers) if d is not None}
        names.update({f"y{j}": self.sig(i, j) for j in range(len(info.outputs))})
        if i in self.plan.x_slices:
            a, b = self.plan.x_slices[i]
            names.update({f"x{k}": f"q{a + k}" for k in range(b - a)})
            names.update({f"dx{k}": f"d{a + k}" for k in range(b - a)})
        if i in self.plan.m_slices:
            a, b = self.plan.m_slices[i]
            names.update({f"m{k}": f"M[{a + k}]" for k in range(b - a)})
            names.update({f"nm{k}": f"nm{a + k}" for k in range(b - a)})
        names.update({f"w{k}": f"w{i}_{k}" for k in range(16)})
        return names

    def kernel_lines(self, i: int, what: str) -> list[str]:
        names = self.kernel_names(i)
        return [f"{rename(line, names)}  # K{i} {what}" for line in getattr(self.kernels[i], what)]

    def derivative(self, i: int) -> list[str]:
        """The statements leaving block i's derivatives in d<a>..d<b-1>."""
        if i in self.kernels:
            return self.kernel_lines(i, "derivative")
        a, b = self.plan.x_slices[i]
        return ["".join(f"d{k}, " for k in range(a, b)) + f"= {self.derivative_call(i)}"]

    def derivative_call(self, i: int) -> str:
        """Block i's derivative method called, with its modes when it has them."""
        modes = ""
        if i in self.plan.m_slices:
            a, b = self.plan.m_slices[i]
            modes = f", M[{a}:{b}]"
        return f"D{i}(t, xs{i}, {self.inputs_arg(i)}, P{i}{modes})"

    def sig(self, i: int, j: int) -> str:
        return f"s{self.plan.signal_index[(i, j)]}"

    def state_arg(self, i: int) -> str:
        if i in self.plan.x_slices:
            return f"xs{i}"  # the view is taken once per function (see _function)
        if i in self.plan.z_slices:
            a, b = self.plan.z_slices[i]
            return f"Z[{a}:{b}]"
        return "None"

    def inputs_arg(self, i: int) -> str:
        drivers = self.atoms[i].drivers
        if not drivers:
            return "()"
        return "(" + "".join(f"{self.sig(*d)}, " for d in drivers) + ")"

    def deps(self, i: int, fresh: set[int]) -> list[int]:
        info = self.atoms[i].info
        if (self.plan.kind(i) == "discrete" or i in self.plan.inherited) and i not in fresh:
            return []
        if not info.feedthrough:
            return []
        return [d[0] for d in self.atoms[i].drivers]

    def closure(self, targets: list[int], fresh: set[int]) -> set[int]:
        need: set[int] = set()
        stack = list(targets)
        while stack:
            i = stack.pop()
            if i in need:
                continue
            need.add(i)
            stack.extend(self.deps(i, fresh))
        return need

    def outputs(self, need: set[int], fresh: set[int]) -> list[str]:
        lines = []
        for i in self.plan.order:
            if i not in need:
                continue
            info = self.atoms[i].info
            outs = [self.sig(i, j) for j in range(len(info.outputs))]
            if not outs:
                continue
            lhs = ", ".join(outs)
            held = self.plan.kind(i) == "discrete" or i in self.plan.inherited
            if held and i not in fresh:
                lines.append(f"{lhs} = " + ", ".join(f"H[{self.held_index[(i, j)]}]" for j in range(len(outs))))
                continue
            if i in self.kernels:
                lines.extend(self.kernel_lines(i, "output"))
            else:
                u = self.inputs_arg(i) if info.feedthrough else "None"
                lines.append(f"{lhs} = O{i}(t, {self.state_arg(i)}, {u}, P{i})")
            if held:
                for j, s in enumerate(outs):
                    lines.append(f"H[{self.held_index[(i, j)]}] = {s}")
        return lines

    def driver_atoms(self, blocks) -> list[int]:
        return [d[0] for i in blocks for d in self.atoms[i].drivers if d is not None]


_VIEW = re.compile(r"\bxs(\d+)\b")
_FLOAT = re.compile(r"\bq(\d+)\b")


def _function(name: str, args: str, body: list[str], x_slices: dict | None = None, n_x: int = 0,
              rows: bool = False) -> str:
    """A generated function; the state views it uses (xs<i> = x[a:b]) are taken once at its top,
    and, when kernels read the state (q<k>), the state is unpacked there too: as floats, or for a
    batch (rows) as the rows of x, one array over the variants each."""
    used = sorted({int(m) for line in body for m in _VIEW.findall(line)})
    views = [f"xs{i} = x[{x_slices[i][0]}:{x_slices[i][1]}]" for i in used] if x_slices else []
    if any(_FLOAT.search(line) for line in body):
        views.append("".join(f"q{k}, " for k in range(n_x)) + ("= x" if rows else "= x.tolist()"))
    return f"def {name}({args}):\n" + "".join(f"    {line}\n" for line in (views + body or ["pass"]))


FLOAT_STEP_STATES = 16  # up to this many continuous states a single run steps in floats


def _float_function(name: str, body: list[str], x_slices: dict, n_x: int) -> str:
    """A generated function of (t, q0, ..., q<n-1>); blocks called among the kernels get their views
    of an array made from the floats."""
    args = "t, " + ", ".join(f"q{k}" for k in range(n_x))
    used = sorted({int(m) for line in body for m in _VIEW.findall(line)})
    head = []
    if used:
        head.append("x = array((" + "".join(f"q{k}, " for k in range(n_x)) + "), float)")
        head += [f"xs{i} = x[{x_slices[i][0]}:{x_slices[i][1]}]" for i in used]
    return f"def {name}({args}):\n" + "".join(f"    {line}\n" for line in head + body)


_SCALAR_NAMES = {"t", "INF", "NAN"}


def array_safe(k: Kernel) -> bool:
    """Whether a kernel's statements also compute element-wise on arrays (a batch's signals): only
    arithmetic on the signals; a conditional, a boolean operator or a call only of t and literals
    (`a if t >= 1.0 else b`, `sin(6.28 * t)`), since on arrays those would need numpy's forms."""
    def scalar_only(node) -> bool:
        return all(n.id in _SCALAR_NAMES for n in ast.walk(node) if isinstance(n, ast.Name))
    for line in k.output + k.derivative:
        for node in ast.walk(ast.parse(line)):
            if isinstance(node, ast.IfExp) and not scalar_only(node.test):
                return False
            if isinstance(node, ast.BoolOp) and not scalar_only(node):
                return False
            if isinstance(node, ast.Call) and not all(scalar_only(a) for a in node.args) or \
                    isinstance(node, ast.Call) and node.keywords:
                return False
    return True


def block_kernels(plan: ExecutionPlan, params: dict[int, Params], arrays: list | None = None) -> dict[int, Kernel]:
    """The kernels of the blocks that have one for these (scalar) parameters; the others are called.

    Kernels compute on floats: a block fed by a vector signal (a state_space with several
    outputs, or anything downstream of one) keeps its methods, as does a block whose state
    is sampled or MAJOR (it lives in Z and its methods update it). arrays (a batch): a swept
    value becomes `LA[k]`, its place in arrays (kernel.array_literals); a kernel whose writing
    needs one number where a variant has its own (a flag, a float()) is left out.
    """
    atoms = plan.checked.atoms
    vector = {i for i, a in enumerate(atoms) if a.info.block.vector_valued(params[i])}
    grew = True
    while grew:  # vectors flow through whatever they feed
        grew = False
        for i, a in enumerate(atoms):
            if i not in vector and any(d is not None and d[0] in vector for d in a.drivers):
                vector.add(i)
                grew = True
    out = {}
    for i, a in enumerate(atoms):
        if i in plan.z_slices or i in vector:
            continue
        n = len(arrays or ())
        try:
            with array_literals(arrays) if arrays is not None else nullcontext():
                k = a.info.block.kernel(params[i])
        except NotScalar:
            k = None
        except (ValueError, TypeError):  # a batch: a truth value or a float() of one value per variant
            if arrays is None:
                raise
            del arrays[n:]
            k = None
        if k is not None:
            out[i] = k
    return out


def compile_plan(plan: ExecutionPlan, params: dict[int, Params] | None = None, *,
                 fused: bool = True) -> CompiledSystem:
    """Generate and compile the evaluation functions; params overrides blocks' prepared params.

    fused: for single runs, with the blocks' kernels; False for a batch (states of shape (n_x, B)).
    """
    atoms = plan.checked.atoms
    ns: dict = {"empty_like": np.empty_like, "np": np, "array": np.array, **HELPERS}
    held_index: dict[tuple[int, int], int] = {}
    for i in range(len(atoms)):
        if plan.kind(i) == "discrete" or i in plan.inherited:
            for j in range(len(atoms[i].info.outputs)):
                held_index[(i, j)] = len(held_index)
    for i, a in enumerate(atoms):
        b = a.info.block
        ns[f"O{i}"] = b.output
        ns[f"D{i}"] = b.derivative
        ns[f"U{i}"] = b.update
        ns[f"MU{i}"] = b.modes
        ns[f"P{i}"] = (params or {}).get(i, a.info.params)
    Z = _initial_z(plan)
    H: list = [0.0] * len(held_index)
    ns["Z"], ns["H"] = Z, H
    ns["M"], ns["any_ne"] = _initial_m(plan), _any_ne
    P = {i: ns[f"P{i}"] for i in range(len(atoms))}
    arrays: list = []  # a batch: the swept values its kernels read, LA[k]
    kernels = block_kernels(plan, P, None if fused else arrays)
    if not fused:  # a batch: the kernels that compute on arrays as they stand
        kernels = {i: k for i, k in kernels.items() if i not in plan.m_slices and array_safe(k)}
    ns["LA"] = arrays
    gen = _Gen(plan, held_index, kernels, rows=not fused)
    sig_of = plan.checked.signals
    log_names = list(plan.checked.log)
    log_atoms = [sig_of[n][0] for n in log_names]
    log_tuple = "return (" + "".join(f"{gen.sig(*sig_of[n])}, " for n in log_names) + ")"

    cont = sorted(plan.x_slices)
    need = gen.closure(gen.driver_atoms(cont), set())
    body = gen.outputs(need, set())
    if fused:
        for i in cont:
            body.extend(gen.derivative(i))
        derivs = "".join(f"d{k}, " for k in range(plan.n_x))
        floats_body = body + [f"return ({derivs})"]
        body.append(f"return array(({derivs}), float)")
    else:
        body.append("dx = empty_like(x)")
        for i in cont:
            a, b = plan.x_slices[i]
            if i in gen.kernels:  # rows of arrays (or numbers, broadcast)
                body.extend(gen.derivative(i))
                body.extend(f"dx[{k}] = d{k}" for k in range(a, b))
            else:
                body.append(f"dx[{a}:{b}] = {gen.derivative_call(i)}")
        body.append("return dx")
    n_x = plan.n_x
    src = {"rhs": _function("rhs", "t, x", body, plan.x_slices, n_x, gen.rows)}
    if fused and 0 < n_x <= FLOAT_STEP_STATES:
        # the same right-hand side on floats in and out, for the float step (float_step below)
        src["rhs_floats"] = _float_function("rhs_floats", floats_body, plan.x_slices, n_x)

    need = gen.closure(log_atoms, set())
    src["signals"] = _function("signals", "t, x", gen.outputs(need, set()) + [log_tuple], plan.x_slices, n_x, gen.rows)

    need = gen.closure(gen.driver_atoms(plan.major), set())
    body = gen.outputs(need, set())
    for i in plan.major:
        if i in plan.z_slices:
            a, b = plan.z_slices[i]
            body.append(f"Z[{a}:{b}] = U{i}(t, Z[{a}:{b}], {gen.inputs_arg(i)}, P{i})")
    src["major_update"] = _function("major_update", "t, x", body, plan.x_slices, n_x, gen.rows)

    modal = sorted(plan.m_slices)
    if modal:
        # modes: mode_update sets them after each accepted step from the blocks' modes() (True when
        # one changed); mode_check says whether one would change at (t, x), setting nothing (to
        # locate a switch inside a step)
        need = gen.closure(gen.driver_atoms(modal), set())
        for name, setting in (("mode_update", True), ("mode_check", False)):
            body = gen.outputs(need, set()) + ["changed = False"]
            for i in modal:
                a, b = plan.m_slices[i]
                if i in gen.kernels and gen.kernels[i].modes:  # floats: nm<k> compared one by one
                    body += gen.kernel_lines(i, "modes")
                    for k in range(a, b):
                        body += ([f"if nm{k} != M[{k}]:", f"    M[{k}] = nm{k}", "    changed = True"] if setting
                                 else [f"if nm{k} != M[{k}]:", "    return True"])
                    continue
                body += [f"m = MU{i}(t, xs{i}, {gen.inputs_arg(i)}, P{i})"]
                body += ([f"if any_ne(m, M[{a}:{b}]):", f"    M[{a}:{b}] = m", "    changed = True"] if setting
                         else [f"if any_ne(m, M[{a}:{b}]):", "    return True"])
            src[name] = _function(name, "t, x", body + ["return changed"], plan.x_slices, n_x, gen.rows)

    every = set(range(len(atoms)))
    fresh = {i for i in every if plan.kind(i) == "discrete" or i in plan.inherited}
    src["init"] = _function("init", "t, x", gen.outputs(every, fresh) + [log_tuple], plan.x_slices, n_x, gen.rows)

    fns = {}
    for name, code in src.items():
        exec(compile(code, f"<gflow plan: {name}>", "exec"), ns)
        fns[name] = ns[name]
    sys = CompiledSystem(plan, fns["rhs"], fns["signals"], fns["major_update"], fns["init"], Z, H,
                         _initial_x(plan), log_names, src, {}, ns, ns["M"], fns.get("mode_update"),
                         fns.get("mode_check"))
    sys._gen = gen  # type: ignore[attr-defined]
    sys._log_tuple = log_tuple  # type: ignore[attr-defined]
    return sys


def _any_ne(new, old) -> bool:
    """Whether new mode values (a tuple of floats or of arrays over a batch) differ from the held ones."""
    for k, v in enumerate(new):
        if np.any(v != old[k]):
            return True
    return False


def _build_hit(sys: CompiledSystem, rates: frozenset) -> Callable:
    plan = sys.plan
    gen: _Gen = sys._gen  # type: ignore[attr-defined]
    fresh = {i for r in rates for i in plan.rate_blocks[r]} | {i for i, rs in plan.inherited.items() if rs & rates}
    body = gen.outputs(set(range(len(plan.checked.atoms))), fresh)
    for r in sorted(rates):
        for i in plan.rate_blocks[r]:
            if i in plan.z_slices:
                a, b = plan.z_slices[i]
                body.append(f"Z[{a}:{b}] = U{i}(t, Z[{a}:{b}], {gen.inputs_arg(i)}, P{i})")
    body.append(sys._log_tuple)  # type: ignore[attr-defined]
    key = "hit_" + "_".join(str(plan.rates.index(r)) for r in sorted(rates))
    code = _function(key, "t, x", body, plan.x_slices, plan.n_x, gen.rows)
    sys.source[key] = code
    exec(compile(code, f"<gflow plan: {key}>", "exec"), sys._namespace)
    return sys._namespace[key]


def is_major(timing) -> bool:
    return timing == MAJOR
