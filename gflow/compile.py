"""The hot path, compiled once from an ExecutionPlan into straight-line Python functions.

`Generator` writes one function per evaluation mode of the plan (rhs, signals, init,
major_update, the modes' update and check, one per set of sample rates that hit together):
a fixed sequence of the blocks' kernels and calls of their methods, with signals in local
variables, so no dict lookups, graph walks or per-block objects per step. The code is
generated from the plan's indices and the blocks' kernels only (never from diagram text), so
nothing a user writes is executed. Every generated line that computes for a block is listed in
its function's line table as (block, role), which the simulator reads when a function raises.

A single run (fused=True, the default) pastes the kernels rendered on floats
(gflow.codegen.python_floats): the state arrives unpacked into floats q0, q1, ... and the
derivatives leave as one array. A batch (fused=False, states of shape (n_x, B)) pastes their
numpy rendering (gflow.codegen.numpy) on the state's rows, swept values as LA[k]. Blocks
without a kernel are called through their methods in both.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .block import Params
from .codegen import numpy as numpy_renderer
from .codegen import python_floats
from .codegen.form import Kernel, NotScalar
from .codegen.literals import FLOATS, TableLiterals
from .codegen.walk import PlanWalk, Step
from .algebraic import loop_namespace, solve_lines
from .plan import ExecutionPlan

Origin = tuple[int, str]          # (atom index, "output" | "derivative" | "update" | "modes")
Line = tuple[str, "Origin | None"]  # a generated statement and the block it computes for
FLOAT_STEP_STATES = 16  # up to this many continuous states a single run steps in floats
KERNEL_TEMPS = 16       # w0..w15: a kernel's temporaries
_PLAN_FILE = "<gflow plan: "
_VIEW = re.compile(r"\bxs(\d+)\b")
_FLOAT = re.compile(r"\bq(\d+)\b")


@dataclass
class CompiledSystem:
    """A plan's generated functions and the state they share (Z, H, M live in their namespace)."""

    plan: ExecutionPlan
    rhs: Callable            # (t, x) -> dx, discrete outputs held
    signals: Callable        # (t, x) -> tuple of logged signals, discrete outputs held
    major_update: Callable   # (t, x) -> None: update MAJOR blocks after an accepted step
    init: Callable           # (t, x) -> tuple: all discrete outputs computed, nothing updated
    Z: np.ndarray            # discrete states (updated in place)
    H: list                  # held discrete outputs
    x0: np.ndarray
    log_names: list[str]
    source: dict[str, str]   # generated code, for `gflow check --code` and debugging
    origins: dict[str, dict[int, Origin]]  # function -> line number -> (block, role)
    namespace: dict
    generator: "Generator"
    held_index: dict[tuple[int, int], int]  # (block, output) -> its place in H
    M: np.ndarray = None                 # modes of continuous blocks (held over each step)
    mode_update: Callable | None = None  # (t, x) -> bool: modes set after an accepted step; True if one changed
    mode_check: Callable | None = None   # (t, x) -> bool: whether a mode would change at (t, x); sets nothing
    _hits: dict = field(default_factory=dict)  # hit functions and float steps, made on first use

    # the names the live panel (gflow/panel) swaps code through
    @property
    def _namespace(self) -> dict:
        return self.namespace

    @property
    def _gen(self) -> "Generator":
        return self.generator

    @_gen.setter
    def _gen(self, gen: "Generator") -> None:
        self.generator = gen

    def origin(self, function: str, line: int) -> Origin | None:
        """(block, role) of a generated function's line, or None: a line of the engine's own."""
        return self.origins.get(function, {}).get(line)

    def _load(self, name: str, code: str, table: dict[int, Origin]) -> Callable:
        self.source[name] = code
        self.origins[name] = table
        exec(compile(code, f"{_PLAN_FILE}{name}>", "exec"), self.namespace)
        return self.namespace[name]

    def hit(self, rates: frozenset) -> Callable:
        """(t, x) -> logged tuple: outputs with fresh values for blocks of these rates, then updates."""
        fn = self._hits.get(rates)
        if fn is None:
            name, code, table = self.generator.hit(rates)
            fn = self._hits[rates] = self._load(name, code, table)
        return fn

    def float_step(self, tab, rtol: float, atol: float) -> Callable | None:
        """step(t, x, h, k1, t_cap) -> (x_new, stages, err) of an explicit tableau in floats (solvers'
        float_stepper_source on this system's rhs_floats), or None where it does not apply: a batch,
        no continuous state or too many, a method that is not a tableau, atol 0 (a division by 0)."""
        from .solvers import ButcherTableau, float_stepper_source
        F = self.namespace.get("rhs_floats")
        if F is None or not isinstance(tab, ButcherTableau) or (tab.adaptive and not atol > 0):
            return None
        key = ("float_step", tab.name, rtol, atol)
        fn = self._hits.get(key)
        if fn is None:
            code = float_stepper_source(tab, self.plan.n_x, rtol, atol)
            name = f"step_{tab.name}"
            self.source[name] = code
            ns = {"F": F, "array": np.array, "sqrt": math.sqrt}
            exec(compile(code, f"{_PLAN_FILE}{name}>", "exec"), ns)
            fn = self._hits[key] = ns["step"]
        return fn

    def reset(self, batch: int | None = None) -> np.ndarray:
        """Fresh discrete states and held values; returns a fresh copy of x0."""
        z0 = _initial(self.plan, self.plan.z_slices, self.plan.n_z, "x0")
        if batch is not None:
            z0 = np.repeat(z0[:, None], batch, axis=1)
            x0 = np.repeat(self.x0[:, None], batch, axis=1)
        else:
            x0 = self.x0.copy()
        self.Z = self.namespace["Z"] = z0
        m0 = _initial(self.plan, self.plan.m_slices, self.plan.n_m, "m0")
        self.M = self.namespace["M"] = m0 if batch is None else np.repeat(m0[:, None], batch, axis=1)
        for k in range(len(self.H)):
            self.H[k] = 0.0
        return x0


def _initial(plan: ExecutionPlan, slices: dict, n: int, attr: str) -> np.ndarray:
    """The blocks' initial values (info.x0 or info.m0) laid out over their slices."""
    v = np.zeros(n)
    for i, (a, b) in slices.items():
        v[a:b] = getattr(plan.checked.atoms[i].info, attr)
    return v


def _function(name: str, args: str, head: list[str], body: list[Line]) -> tuple[str, dict[int, Origin]]:
    """The source of `def name(args)` with head then body, and its line table (1-based line -> origin)."""
    lines = [f"def {name}({args}):"] + [f"    {h}" for h in head]
    table: dict[int, Origin] = {}
    for text, origin in body or [("pass", None)]:
        lines.append(f"    {text}")
        if origin is not None:
            table[len(lines)] = origin
    return "\n".join(lines) + "\n", table


class Generator(PlanWalk):
    """Writes the plan's functions; each public method returns (source, line table) of one of them.
    What each computes, in which order, is the plan's walk (gflow.codegen.walk), read here as Python."""

    def __init__(self, plan: ExecutionPlan, kernels: dict[int, Kernel], batch: bool):
        self.plan = plan
        self.atoms = plan.checked.atoms
        self.kernels = kernels
        self.batch = batch  # a batch: kernels on the state's rows, in their numpy rendering
        self.render = numpy_renderer.render if batch else python_floats.render
        self.held_index: dict[tuple[int, int], int] = {}
        for i in range(len(self.atoms)):
            if self.held(i):
                for j in range(len(self.atoms[i].info.outputs)):
                    self.held_index[(i, j)] = len(self.held_index)
        sig_of = plan.checked.signals
        self.log_atoms = [sig_of[n][0] for n in plan.checked.log]
        self.log_return = "return (" + "".join(f"{self.sig(*sig_of[n])}, " for n in plan.checked.log) + ")"

    # --- names -----------------------------------------------------------------------------
    def sig(self, i: int, j: int) -> str:
        return f"s{self.plan.signal_index[(i, j)]}"

    def state_arg(self, i: int) -> str:
        if i in self.plan.x_slices:
            return f"xs{i}"  # the view is taken once per function (see head)
        if i in self.plan.z_slices:
            a, b = self.plan.z_slices[i]
            return f"Z[{a}:{b}]"
        return "None"

    def inputs_arg(self, i: int) -> str:
        drivers = self.atoms[i].drivers
        if not drivers:
            return "()"
        return "(" + "".join(f"{self.sig(*d)}, " for d in drivers) + ")"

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
        names.update({f"w{k}": f"w{i}_{k}" for k in range(KERNEL_TEMPS)})
        return names

    def kernel_lines(self, i: int, role: str) -> list[Line]:
        """Block i's statements for role, renamed and rendered; the comment tells a reader of
        `gflow check --code` whose they are (the line table is what error attribution reads)."""
        names = self.kernel_names(i)
        return [(f"{self.render(line, names)}  # K{i} {role}", (i, role)) for line in getattr(self.kernels[i], role)]


    # --- the Python of the steps ---------------------------------------------------------------
    def outputs(self, need: set[int], fresh: set[int]) -> list[Line]:
        """The outputs of the blocks in need, in the plan's order; held ones read from H unless fresh."""
        return self.output_lines(self.output_steps(need, fresh))

    def output_lines(self, steps: list[Step]) -> list[Line]:
        lines: list[Line] = []
        for k, (how, i, role) in enumerate(steps):
            if how == "solve":  # an algebraic loop: its blocks as a function of the cut values, solved
                lines += solve_lines(self, role, steps[k + 1:])
                continue
            if role != "output":
                continue
            info = self.atoms[i].info
            outs = [self.sig(i, j) for j in range(len(info.outputs))]
            if how == "held":
                lines.append((", ".join(outs) + " = " + ", ".join(f"H[{self.held_index[(i, j)]}]"
                                                                   for j in range(len(outs))), None))
            elif how == "kernel":
                lines += self.kernel_lines(i, "output")
            elif how == "call":
                u = self.inputs_arg(i) if info.feedthrough else "None"
                lines.append((f"{', '.join(outs)} = O{i}(t, {self.state_arg(i)}, {u}, P{i})", (i, "output")))
            elif how == "store":
                lines += [(f"H[{self.held_index[(i, j)]}] = {s}", None) for j, s in enumerate(outs)]
        return lines

    def derivative_call(self, i: int) -> str:
        """Block i's derivative method called, with its modes when it has them."""
        modes = ""
        if i in self.plan.m_slices:
            a, b = self.plan.m_slices[i]
            modes = f", M[{a}:{b}]"
        return f"D{i}(t, xs{i}, {self.inputs_arg(i)}, P{i}{modes})"

    def derivative(self, step: Step) -> list[Line]:
        """The statements leaving block i's derivatives in d<a>..d<b-1> (floats, or rows of a batch)."""
        i = step.block
        if step.how == "kernel":
            return self.kernel_lines(i, "derivative")
        a, b = self.plan.x_slices[i]
        return [("".join(f"d{k}, " for k in range(a, b)) + f"= {self.derivative_call(i)}", (i, "derivative"))]

    def updates(self, blocks) -> list[Line]:
        lines = []
        for i in blocks:
            if i in self.plan.z_slices:
                a, b = self.plan.z_slices[i]
                lines.append((f"Z[{a}:{b}] = U{i}(t, Z[{a}:{b}], {self.inputs_arg(i)}, P{i})", (i, "update")))
        return lines

    def head(self, body: list[Line]) -> list[str]:
        """The state views the body uses (xs<i> = x[a:b]), taken once, and the state unpacked into
        q0, q1, ... when kernels read it: floats, or for a batch the rows of x."""
        text = [t for t, _ in body]
        used = sorted({int(m) for line in text for m in _VIEW.findall(line)})
        head = [f"xs{i} = x[{self.plan.x_slices[i][0]}:{self.plan.x_slices[i][1]}]" for i in used]
        if any(_FLOAT.search(line) for line in text):
            head.append("".join(f"q{k}, " for k in range(self.plan.n_x)) + ("= x" if self.batch else "= x.tolist()"))
        return head

    def function(self, name: str, body: list[Line]) -> tuple[str, dict[int, Origin]]:
        return _function(name, "t, x", self.head(body), body)

    # --- the functions ---------------------------------------------------------------------
    def rhs_body(self) -> list[Line]:
        steps = self.steps("rhs")
        body = self.output_lines(steps)
        for step in steps:
            if step.role == "derivative":
                body += self.derivative(step)
        return body

    def rhs(self) -> tuple[str, dict[int, Origin]]:
        """(t, x) -> dx."""
        if not self.batch:
            return self.function("rhs", self.rhs_body() + [(f"return array(({self.derivs()}), float)", None)])
        steps = self.steps("rhs")
        body = self.output_lines(steps) + [("dx = empty_like(x)", None)]
        for step in (s for s in steps if s.role == "derivative"):
            i = step.block
            a, b = self.plan.x_slices[i]
            if step.how == "kernel":  # rows of arrays (or numbers, broadcast)
                body += self.derivative(step) + [(f"dx[{k}] = d{k}", None) for k in range(a, b)]
            else:
                body.append((f"dx[{a}:{b}] = {self.derivative_call(i)}", (i, "derivative")))
        return self.function("rhs", body + [("return dx", None)])

    def derivs(self) -> str:
        return "".join(f"d{k}, " for k in range(self.plan.n_x))

    def rhs_floats(self) -> tuple[str, dict[int, Origin]]:
        """(t, q0, ..., q<n-1>) -> tuple of derivatives, for the float step; blocks called among the
        kernels get their views of an array made from the floats."""
        n_x = self.plan.n_x
        body = self.rhs_body() + [(f"return ({self.derivs()})", None)]
        used = sorted({int(m) for t, _ in body for m in _VIEW.findall(t)})
        head = []
        if used:
            head.append("x = array((" + "".join(f"q{k}, " for k in range(n_x)) + "), float)")
            head += [f"xs{i} = x[{self.plan.x_slices[i][0]}:{self.plan.x_slices[i][1]}]" for i in used]
        return _function("rhs_floats", "t, " + ", ".join(f"q{k}" for k in range(n_x)), head, body)

    def signals(self) -> tuple[str, dict[int, Origin]]:
        """(t, x) -> the logged signals, discrete outputs held."""
        return self.function("signals", self.output_lines(self.steps("signals")) + [(self.log_return, None)])

    def major_update(self) -> tuple[str, dict[int, Origin]]:
        """(t, x) -> None: the MAJOR blocks' states updated after an accepted step."""
        body = self.outputs(self.closure(self.driver_atoms(self.plan.major), set()), set())
        return self.function("major_update", body + self.updates(self.plan.major))

    def init(self) -> tuple[str, dict[int, Origin]]:
        """(t, x) -> the logged signals with every discrete output computed; nothing updated."""
        every = set(range(len(self.atoms)))
        fresh = {i for i in every if self.held(i)}
        return self.function("init", self.outputs(every, fresh) + [(self.log_return, None)])

    def modes(self, setting: bool) -> tuple[str, dict[int, Origin]]:
        """mode_update (setting: the modes set from the blocks' modes after an accepted step; True when
        one changed) or mode_check (whether one would change at (t, x), setting nothing: to locate a
        switch inside a step)."""
        steps = self.steps("modes")
        body = self.output_lines(steps) + [("changed = False", None)]
        for how, i, _ in (s for s in steps if s.role == "modes"):
            a, b = self.plan.m_slices[i]
            if how == "kernel":
                body += self.kernel_lines(i, "modes")
                if self.batch:  # rows of arrays, compared as one
                    new = "(" + "".join(f"nm{k}, " for k in range(a, b)) + ")"
                    body += self.changed(f"any_ne({new}, M[{a}:{b}])", f"M[{a}:{b}] = {new}", setting)
                else:  # floats: nm<k> compared one by one
                    for k in range(a, b):
                        body += self.changed(f"nm{k} != M[{k}]", f"M[{k}] = nm{k}", setting)
                continue
            body.append((f"m = MU{i}(t, xs{i}, {self.inputs_arg(i)}, P{i})", (i, "modes")))
            body += self.changed(f"any_ne(m, M[{a}:{b}])", f"M[{a}:{b}] = m", setting)
        return self.function("mode_update" if setting else "mode_check", body + [("return changed", None)])

    @staticmethod
    def changed(test: str, assign: str, setting: bool) -> list[Line]:
        if setting:
            return [(f"if {test}:", None), (f"    {assign}", None), ("    changed = True", None)]
        return [(f"if {test}:", None), ("    return True", None)]

    def hit(self, rates: frozenset) -> tuple[str, str, dict[int, Origin]]:
        """(name, source, line table) of the function run when the sample rates `rates` hit together:
        fresh outputs of their blocks (and of those they feed that are computed at hits), then updates."""
        plan = self.plan
        fresh = {i for r in rates for i in plan.rate_blocks[r]} | {i for i, rs in plan.inherited.items() if rs & rates}
        body = self.outputs(set(range(len(self.atoms))), fresh)
        for r in sorted(rates):
            body += self.updates(plan.rate_blocks[r])
        name = "hit_" + "_".join(str(plan.rates.index(r)) for r in sorted(rates))
        return (name, *self.function(name, body + [(self.log_return, None)]))


def block_kernels(plan: ExecutionPlan, params: dict[int, Params], w=FLOATS) -> dict[int, Kernel]:
    """The kernels of the blocks that have one for these parameters, written with w; the others are called.

    A block fed by a vector signal (a state_space with several outputs, or anything downstream
    of one) keeps its methods, as does a block whose state is sampled or MAJOR (it lives in Z
    and its methods update it). A batch's writer (TableLiterals) writes a swept value as LA[k];
    a kernel whose writing needs one number where the variants differ (a flag, a float()) is
    left out, its literals taken back from the table.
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
    table = getattr(w, "table", None)
    out = {}
    for i, a in enumerate(atoms):
        if i in plan.z_slices or i in vector:
            continue
        n = len(table) if table is not None else 0
        try:
            k = a.info.block.kernel(params[i], w)
        except NotScalar:
            k = None
        except (ValueError, TypeError):  # a batch: a truth value or a float() of one value per variant
            if table is None:
                raise
            k = None
        if k is None and table is not None:
            del table[n:]
        if k is not None:
            out[i] = k
    return out


def compile_plan(plan: ExecutionPlan, params: dict[int, Params] | None = None, *,
                 fused: bool = True) -> CompiledSystem:
    """Generate and compile the evaluation functions; params overrides blocks' prepared params.

    fused: a single run, kernels on floats; False: a batch (states of shape (n_x, B)), kernels
    in their numpy rendering.
    """
    atoms = plan.checked.atoms
    P = {i: (params or {}).get(i, a.info.params) for i, a in enumerate(atoms)}
    table: list = []  # a batch: the swept values its kernels read, LA[k]
    kernels = block_kernels(plan, P, FLOATS if fused else TableLiterals(table))
    gen = Generator(plan, kernels, batch=not fused)
    ns: dict = {"empty_like": np.empty_like, "np": np, "array": np.array, "any_ne": _any_ne, "LA": table,
                **(python_floats.NAMESPACE if fused else numpy_renderer.NAMESPACE)}
    for i, a in enumerate(atoms):
        b = a.info.block
        ns.update({f"O{i}": b.output, f"D{i}": b.derivative, f"U{i}": b.update, f"MU{i}": b.modes, f"P{i}": P[i]})
    Z = _initial(plan, plan.z_slices, plan.n_z, "x0")
    H: list = [0.0] * len(gen.held_index)
    ns.update(Z=Z, H=H, M=_initial(plan, plan.m_slices, plan.n_m, "m0"))
    ns.update(loop_namespace(plan, P, batch=not fused))  # SOLVE, for the algebraic loops (gflow.algebraic)
    made = {"rhs": gen.rhs(), "signals": gen.signals(), "major_update": gen.major_update(), "init": gen.init()}
    if fused and 0 < plan.n_x <= FLOAT_STEP_STATES:  # the same rhs on floats in and out, for float_step
        made["rhs_floats"] = gen.rhs_floats()
    if plan.m_slices:
        made["mode_update"], made["mode_check"] = gen.modes(True), gen.modes(False)
    system = CompiledSystem(plan=plan, rhs=None, signals=None, major_update=None, init=None, Z=Z, H=H,
                            x0=_initial(plan, plan.x_slices, plan.n_x, "x0"), log_names=list(plan.checked.log),
                            source={}, origins={}, namespace=ns, generator=gen, held_index=gen.held_index,
                            M=ns["M"])
    for name, (code, lines) in made.items():
        fn = system._load(name, code, lines)
        if name != "rhs_floats":
            setattr(system, name, fn)
    return system


def _any_ne(new, old) -> bool:
    """Whether new mode values (a tuple of floats or of arrays over a batch) differ from the held ones."""
    for k, v in enumerate(new):
        if np.any(v != old[k]):
            return True
    return False

