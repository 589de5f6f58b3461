"""Knobs: block parameters changed while the loop runs, by compiling the step anew off the loop's thread and swapping its code in at the next tick.

A compiled step bakes a fused block's parameters into its code as literals (gflow.compile),
so a new value needs new code. `Retuner.prepare` converts, validates and prepares the
block's parameters as the checker does, refuses a value that would change the block's
states, modes, sample times or ports (the plan would no longer hold), and compiles the
whole system with the new parameters; that takes milliseconds, so it runs on the caller's
thread (the panel's server), never in a tick. `Retuner.apply`, called by the loop between
two ticks, gives the running functions the new code objects and the new parameters: the
functions the simulation holds stay the same objects, so the state vector, the discrete
states and the held values carry on untouched.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

from ..block import convert_params
from ..errors import GflowError
from ..params import FLOAT, OPT_FLOAT

TUNABLE_TYPES = (FLOAT, OPT_FLOAT)
SLIDER_STEPS = 200          # a default step is a 200th of the range, rounded to 1, 2 or 5


class KnobError(GflowError, ValueError):
    """A value a knob cannot take: the block refuses it, or it would change the plan."""


@dataclass
class Knob:
    """One control: the parameter `block.param` of atom `atom`, its value now, its range and step."""

    key: str
    atom: int
    block: str
    param: str
    value: float
    lo: float
    hi: float
    step: float
    label: str
    unit: str = ""
    doc: str = ""
    start: float | None = None  # the value a panel run starts with (the `panel:` control's value), else value

    @property
    def initial(self) -> float:
        return self.value if self.start is None else self.start


def knob_for(checked, atom: int, param: str, value: float, lo: float, hi: float, step: float) -> Knob:
    a = checked.atoms[atom]
    decl = type(a.info.block).param(param)
    key = f"{a.info.name}.{param}"
    return Knob(key, atom, a.info.name, param, float(value), lo, hi, step, key, decl.unit, decl.doc)


def _nice(x: float) -> float:
    """The 1-2-5 number nearest below x (x > 0)."""
    e = math.floor(math.log10(x))
    for m in (5, 2, 1):
        if m * 10 ** e <= x:
            return m * 10.0 ** e
    return 10.0 ** e


def default_range(value: float, decl) -> tuple[float, float, float]:
    """(low, high, step) about a value: 0 to twice it (its sign kept), within the parameter's bounds."""
    v = float(value)
    lo, hi = (0.0, 2 * v) if v > 0 else (2 * v, 0.0) if v < 0 else (0.0, 1.0)
    if decl is not None:
        if decl.ge is not None:
            lo = max(lo, decl.ge)
        if decl.le is not None:
            hi = min(hi, decl.le)
        if decl.gt is not None and lo <= decl.gt:
            lo = decl.gt + (hi - decl.gt) / SLIDER_STEPS
        if decl.lt is not None and hi >= decl.lt:
            hi = decl.lt - (decl.lt - lo) / SLIDER_STEPS
    return lo, hi, _nice((hi - lo) / SLIDER_STEPS)


def _structure(block, p) -> tuple:
    """What the plan was built on: states, modes, timing, ports (feedthrough is compared apart)."""
    return (block.state_size(p), block.mode_count(p), block.timing(p),
            tuple(x.name for x in block.input_ports(p)), tuple(x.name for x in block.output_ports(p)))


def _initial(block, p) -> tuple:
    return tuple(float(v) for v in block.initial_state(p)) if block.state_size(p) else ()


def _raw(atom) -> dict:
    return {k: v.value for k, v in atom.spec.params.items()}


def tunable_params(atom) -> dict[str, float]:
    """{name: value} of the block's float parameters written in its entry that a knob may set:
    those a different value of which leaves its states, modes, sample times and ports as they are,
    and is not an initial value (which a running loop is past)."""
    b = atom.info.block
    cls = type(b)
    raw = _raw(atom)
    base, problems = convert_params(cls, raw)
    if problems:
        return {}
    ref = _structure(b, atom.info.params)
    out = {}
    for decl in cls.params:
        v = base.get(decl.name)
        if decl.type not in TUNABLE_TYPES or decl.name not in raw or v is None or not math.isfinite(v):
            continue
        trial = v * 1.25 if v else 0.5
        p, bad = convert_params(cls, {**raw, decl.name: trial})
        try:
            q = b.prepare(p) if not bad else None
            same = q is not None and _structure(b, q) == ref and _initial(b, q) == _initial(b, atom.info.params)
        except (ValueError, TypeError, ZeroDivisionError, ArithmeticError):
            same = False
        if same:
            out[decl.name] = float(v)
    return out


@dataclass
class Swap:
    """New code and parameters for a running system, ready to be applied between two ticks."""

    params: dict            # atom -> prepared Params
    codes: dict             # function name -> code object
    hits: dict              # rates -> code object of that hit function
    gen: object
    values: dict            # (atom, param) -> value, what the swap sets
    sources: dict = field(default_factory=dict)   # function name -> its new text (gflow check --code's)
    compile_s: float = 0.0
    applied_s: float = 0.0
    keys: list = field(default_factory=list)


class Retuner:
    """Sets knob values of one compiled system: prepare() off the loop, apply() between ticks."""

    def __init__(self, system, checked):
        self.system = system
        self.checked = checked
        self.values: dict[tuple[int, str], float] = {}   # what the running code has now
        self.requested: dict[tuple[int, str], float] = {}  # ... and what the swaps prepared so far set
        self._params: dict[int, object] = {}              # atom -> the latest prepared parameters

    def prepared(self, atom: int, updates: dict) -> object:
        """The block's prepared parameters with updates, as the checker prepares them; KnobError if refused."""
        a = self.checked.atoms[atom]
        b = a.info.block
        raw = _raw(a)
        raw.update({p: v for (i, p), v in self.requested.items() if i == atom})
        raw.update(updates)
        p, problems = convert_params(type(b), raw)
        what = ", ".join(f"{a.info.name}.{k} = {v:g}" for k, v in updates.items())
        if problems:
            raise KnobError(f"{what}: " + "; ".join(f"{k} {why}" for k, why in problems))
        bad = list(b.validate(p))
        if bad:
            raise KnobError(f"{what}: " + "; ".join(w for _, w, _ in bad))
        try:
            new = b.prepare(p)
        except (ValueError, TypeError, ArithmeticError) as e:
            raise KnobError(f"{what}: {e}") from None
        if _structure(b, new) != _structure(b, a.info.params) or (b.feedthrough(new) and not a.info.feedthrough):
            raise KnobError(f"{what} changes the block's states, sample times, ports or feedthrough, which the "
                            "running plan is built on; stop, then start again with this value")
        return new

    def prepare(self, changes: dict[int, dict[str, float]]) -> Swap:
        """Compile the system with these changes {atom: {param: value}}; raises KnobError."""
        from ..compile import compile_plan
        t0 = time.perf_counter()
        sys_ = self.system
        ns = sys_.namespace
        n = len(self.checked.atoms)
        fresh = {i: self.prepared(i, upd) for i, upd in changes.items()}
        params = {j: fresh.get(j, self._params.get(j, ns[f"P{j}"])) for j in range(n)}
        new = compile_plan(sys_.plan, params=params)
        codes = {name: new.namespace[name].__code__ for name in new.source
                 if callable(ns.get(name)) and hasattr(ns[name], "__code__")}
        hits = {}
        for key in [k for k in list(sys_._hits) if isinstance(k, frozenset)]:
            hits[key] = new.hit(key).__code__
        values = {(i, p): float(v) for i, upd in changes.items() for p, v in upd.items()}
        keys = [f"{self.checked.atoms[i].info.name}.{p}" for i, p in values]
        self._params.update(fresh)  # a later swap carries these too: swaps are applied in order
        self.requested.update(values)
        return Swap(dict(self._params), codes, hits, new.generator, values, compile_s=time.perf_counter() - t0, keys=keys,
                    sources={name: new.source[name] for name in codes})

    def apply(self, swap: Swap) -> None:
        """Give the running functions the swap's code and parameters (call between two ticks)."""
        t0 = time.perf_counter()
        sys_ = self.system
        ns = sys_.namespace
        for name, code in swap.codes.items():
            ns[name].__code__ = code
            sys_.source[name] = swap.sources.get(name, sys_.source.get(name))
        for key in [k for k in list(sys_._hits) if isinstance(k, frozenset)]:
            if key in swap.hits:
                sys_._hits[key].__code__ = swap.hits[key]
            else:  # built since prepare(): built again, from the new code's generator
                del sys_._hits[key]
        sys_.generator = swap.gen
        for i, p in swap.params.items():
            ns[f"P{i}"] = p
        self.values.update(swap.values)
        swap.applied_s = time.perf_counter() - t0
