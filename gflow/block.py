"""The block contract: ports, parameters and state declared as class data, behaviour as pure methods.

How to add a block type (one class in one module of blocks/):

1. Subclass `Block` and set `type_name` (the snake_case name used in diagrams) and a
   docstring whose first line says what the block does.
2. Declare `inputs` and `outputs` as tuples of `Port(name, unit, doc)`; override
   `input_ports(p)` / `output_ports(p)` when the count depends on parameters (sum, product).
3. Declare `params` as a tuple of `Param(name, type, unit, default, doc, checks...)`. Checks
   are declarative (`gt=0`, `ge=`, `lt=`, `le=`, `choices=`, `pattern=`, `min_len=`); a
   check that relates parameters goes in `validate(p)`, which yields (param, what, fix).
4. Declare the state: `n_states` (an int or a method of p) and the timing: continuous
   (`sample_time = None`, the default, unless the block has a `sample_time` parameter),
   a sample time in seconds, or `MAJOR` (updated once per accepted solver step; at a source's
   breakpoint and at a sample hit twice: with the left limit the step's stages saw, then with
   the value from it on).
   Continuous blocks' states are integrated (`derivative`); sampled and MAJOR blocks'
   states are replaced by `update` at their hits.
5. Declare `direct_feedthrough` (a bool or a method of p): True when `output` reads `u`.
   The contract test checks the claim. A block without state whose `output` reads `t`
   itself declares `reads_time = True`; without it, a block fed only by sampled signals is
   computed at their hits and held between (plan.inherited).
6. Write the pure methods: `prepare(p)` (derived constants, once, returns p), optionally
   `initial_state(p)`, then `output(t, x, u, p)` and `derivative(t, x, u, p)` or
   `update(t, x, u, p)`. `x` is this block's slice of the state (None when it has none),
   `u` a tuple of input values. `output` returns the value of a one-output block, or a
   tuple with one value per output port. Values are floats or numpy arrays: write them
   with numpy ufuncs so a batch of variants (arrays) runs through the same code.
7. Sources with discontinuities in time list them in `breakpoints(p, stop)` so variable-step
   solvers land on them.
8. A continuous block whose right-hand side switches (a clamping integrator) may declare
   `n_modes` (an int or a method of p): mode values held constant over each solver step and
   set after every accepted step by `modes(t, x, u, p)` (returns one value per mode). Its
   `derivative(t, x, u, p, m)` then gets them as `m` (None from a caller outside the engine,
   which must then decide the switch itself). Holding the switch over a step keeps the
   right-hand side smooth inside every step, so an adaptive solver does not chatter where a
   trajectory slides along the switching surface (Simulink's modes do the same). A
   variable-step solver ends the step in which a mode switches at the switch, located by
   calling `modes` on the step's dense output: keep it a cheap pure function of (t, x, u).
9. Write the arithmetic once (gflow/kernel.py): a nonlinear block subclasses
   `KernelMethods` and writes `arithmetic(p, w)`, statements in the expression form
   (gflow/codegen/form.py), from which its output, derivative, modes and (sampled: `zn<k>`
   statements) update are derived; a linear one subclasses `LinearKernel`, whose kernel comes
   from `linearize`. Runs fuse the kernel in place of the method calls (a sampled block's
   state lives in Z: runs call its update). Blocks with MAJOR state keep hand-written methods.
   The contract test checks every kernel against the methods and linear ones against (A, B, C, D).
10. A block that talks to a board under --target hardware sets `hardware = True` and returns
   from `hardware_io(p)` an IODecl (gflow/iodecl.py): the kind of I/O, device, channels,
   actuation and safe value. Its readings arrive in, and its command leaves from, its
   discrete state, as gflow/iodecl.py says; the hardware layer reads nothing else of it.
11. What the tools around the engine ask a block, each with a default that fits most blocks
   (so the engine never names a block type):
   - `icon(p)`: how `gflow draw` shows it, an `Icon` (shape, rows of text or fractions; the
     strings written with gflow.notation). Default: a box listing the parameters that differ
     from their defaults.
   - `output_limits(p)`: the range it clips its output to, a `Limits` (lower, upper, and how
     its state behaves while limited), or None (the default: it does not clip).
   - `tuning_gains`: the parameters `gflow tune` may search (positive gains, in log scale);
     empty (the default): the block is not tunable.
   - `input_signs(p)`: the sign of each input of a block that adds its inputs (+1 or -1),
     or None (the default); `setpoint_input(p)`: the input that takes a loop's set point
     when the block reads set point and measurement apart, or None (the default). Tuning
     finds a loop's reference through them.

The class is checked when it is defined (`__init_subclass__`) and registered in REGISTRY.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any, ClassVar, Iterable

import numpy as np

from .notation import MINUS, text
from .params import ParamType, ParamTypeError


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()
MAJOR = "major"  # timing of a block updated once per accepted step (rate limiter)


@dataclass(frozen=True)
class Port:
    name: str
    unit: str = ""
    doc: str = ""


@dataclass(frozen=True)
class Param:
    name: str
    type: ParamType
    unit: str = ""
    default: Any = REQUIRED
    doc: str = ""
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    choices: tuple | None = None
    pattern: str | None = None
    min_len: int | None = None

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def convert(self, raw: Any) -> Any:
        """Convert and check a raw value; ParamTypeError says what is wrong."""
        value = self.type.convert(raw)
        self.check(value)
        return value

    def check(self, value: Any) -> None:
        if value is None:
            return
        if self.choices is not None and value not in self.choices:
            raise ParamTypeError(f"must be one of {', '.join(map(str, self.choices))}; got {value!r}")
        if self.pattern is not None and isinstance(value, str) and not re.fullmatch(self.pattern, value):
            raise ParamTypeError(f"'{value}' does not have the form {self.pattern_text()}")
        if self.min_len is not None and np.size(value) < self.min_len:
            raise ParamTypeError(f"needs at least {self.min_len} item{'s' if self.min_len > 1 else ''}, got {np.size(value)}")
        if isinstance(value, (int, float, np.ndarray)) and not isinstance(value, bool):
            arr = np.asarray(value)
            if arr.dtype.kind == "c":
                return
            for bound, op, word in ((self.gt, np.greater, ">"), (self.ge, np.greater_equal, ">="),
                                    (self.lt, np.less, "<"), (self.le, np.less_equal, "<=")):
                if bound is not None and arr.size and not np.all(op(arr, bound)):
                    shown = value if arr.ndim == 0 else arr.tolist()
                    raise ParamTypeError(f"must be {word} {bound:g}; got {shown}")

    def pattern_text(self) -> str:
        return {r"[+-]+": "a string of + and - signs such as \"+-\"",
                r"[*/]+": "a string of * and / such as \"*/\""}.get(self.pattern or "", self.pattern or "")

    def constraint_text(self) -> str:
        parts = []
        for bound, word in ((self.gt, ">"), (self.ge, ">="), (self.lt, "<"), (self.le, "<=")):
            if bound is not None:
                parts.append(f"{word} {bound:g}")
        if self.choices is not None:
            parts.append("one of " + ", ".join(map(str, self.choices)))
        if self.pattern is not None:
            parts.append(self.pattern_text())
        if self.min_len is not None:
            parts.append(f"at least {self.min_len} items")
        return "; ".join(parts)


ICON_SHAPES = ("box", "junction", "triangle", "port_in", "port_out")
ICON_PARAM_ROWS = 4          # the default icon lists at most this many parameters
ICON_VALUE_CHARS = 22        # and cuts a value's text at this length


@dataclass(frozen=True)
class Icon:
    """How `gflow draw` shows a block: a shape and rows of text inside it, top down.

    shape: 'box' (a rounded box, the type name on top, the rows under it), 'junction' (a
    summing circle with one sign per input, `signs`), 'triangle' (a gain: the first row inside),
    'port_in' / 'port_out' (a rounded tag holding the block's name: a diagram's own ports).
    rows: gflow.notation.text(s, bold) lines and gflow.notation.frac(numerator, denominator)
    fractions; signs: '+' or '-' per input of a junction.
    """

    rows: tuple = ()
    shape: str = "box"
    signs: str = ""

    def __post_init__(self):
        if self.shape not in ICON_SHAPES:
            raise ValueError(f"icon shape '{self.shape}' is not one of {', '.join(ICON_SHAPES)}")


@dataclass(frozen=True)
class Limits:
    """The range a block clips its output to (-inf / inf: that side is open), and how its state
    behaves while the output is limited ('clamping anti-windup'; '' for a block without state)."""

    lower: float
    upper: float
    how: str = ""


class Params:
    """A block's converted parameters with attribute access; `prepare` adds derived ones."""

    def __init__(self, **values: Any):
        self.__dict__.update(values)

    def get(self, name: str, default: Any = None) -> Any:
        return self.__dict__.get(name, default)

    def __contains__(self, name: str) -> bool:
        return name in self.__dict__

    def as_dict(self) -> dict:
        return dict(self.__dict__)

    def __repr__(self) -> str:
        return "Params(" + ", ".join(f"{k}={v!r}" for k, v in self.__dict__.items()) + ")"


REGISTRY: dict[str, type["Block"]] = {}
_SNAKE = re.compile(r"[a-z][a-z0-9_]*")
RESERVED_KEYS = ("type", "hardware", "doc")


class Block:
    """Base of every block type; see the module docstring for the contract."""

    type_name: ClassVar[str] = ""
    family: ClassVar[str] = ""
    inputs: ClassVar[tuple[Port, ...]] = (Port("u"),)
    outputs: ClassVar[tuple[Port, ...]] = (Port("y"),)
    params: ClassVar[tuple[Param, ...]] = ()
    n_states: ClassVar[Any] = 0
    n_modes: ClassVar[Any] = 0  # values held over each step, set by `modes` (continuous blocks)
    reads_time: ClassVar[bool] = False  # a stateless block whose output reads t itself, not only u
    sample_time: ClassVar[Any] = None
    direct_feedthrough: ClassVar[Any] = True
    linear: ClassVar[bool] = False  # True: `linearize` gives an exact LTI model
    hardware: ClassVar[bool] = False  # True: talks to a device under --target hardware
    tuning_gains: ClassVar[tuple[str, ...]] = ()  # parameters `gflow tune` may search (positive gains)

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if not cls.type_name:  # abstract intermediate class
            return
        where = f"{cls.__module__}.{cls.__qualname__}"
        if not _SNAKE.fullmatch(cls.type_name):
            raise TypeError(f"{where}: type_name '{cls.type_name}' must be snake_case")
        if cls.type_name in REGISTRY and REGISTRY[cls.type_name].__qualname__ != cls.__qualname__:
            raise TypeError(f"{where}: type '{cls.type_name}' is already registered by "
                            f"{REGISTRY[cls.type_name].__module__}")
        if not (cls.__doc__ or "").strip():
            raise TypeError(f"{where}: a block type needs a docstring")
        for group in ("inputs", "outputs"):
            ports = getattr(cls, group)
            if not all(isinstance(p, Port) for p in ports):
                raise TypeError(f"{where}: {group} must be a tuple of Port")
            if len({p.name for p in ports}) != len(ports):
                raise TypeError(f"{where}: duplicate port names in {group}")
        names = [p.name for p in cls.params]
        if not all(isinstance(p, Param) for p in cls.params):
            raise TypeError(f"{where}: params must be a tuple of Param")
        if len(set(names)) != len(names):
            raise TypeError(f"{where}: duplicate parameter names")
        for p in cls.params:
            if p.name in RESERVED_KEYS:
                raise TypeError(f"{where}: parameter name '{p.name}' is reserved")
            if not p.required and p.default is not None:
                try:
                    p.check(p.type.convert(p.default))
                except ParamTypeError as e:
                    raise TypeError(f"{where}: default of '{p.name}' fails its own check: {e}") from None
        if not cls.family:
            cls.family = cls.__module__.rsplit(".", 1)[-1]
        REGISTRY[cls.type_name] = cls

    # --- declarations that may depend on the parameters --------------------------------
    @classmethod
    def summary(cls) -> str:
        return (cls.__doc__ or "").strip().splitlines()[0]

    @classmethod
    def param(cls, name: str) -> Param | None:
        for p in cls.params:
            if p.name == name:
                return p
        return None

    def input_ports(self, p: Params) -> tuple[Port, ...]:
        return self.inputs

    def output_ports(self, p: Params) -> tuple[Port, ...]:
        return self.outputs

    def state_size(self, p: Params) -> int:
        n = self.n_states
        return int(n(p) if callable(n) else n)

    def mode_count(self, p: Params) -> int:
        n = self.n_modes
        return int(n(p) if callable(n) else n)

    def initial_modes(self, p: Params) -> np.ndarray:
        return np.zeros(self.mode_count(p))

    def modes(self, t, x, u, p):
        """The mode values from this accepted point on (a tuple, one per mode); see n_modes."""
        raise NotImplementedError(f"{self.type_name} declares modes but no modes()")

    def timing(self, p: Params):
        """None (continuous), MAJOR, or (period, offset) in seconds."""
        if "sample_time" in p and self.param("sample_time") is not None:
            if p.sample_time is None:
                return None
            return (float(p.sample_time), float(p.get("offset", 0.0) or 0.0))
        st = self.sample_time
        st = st(p) if callable(st) else st
        if st is None or st == MAJOR:
            return st
        return (float(st), float(p.get("offset", 0.0) or 0.0))

    def feedthrough(self, p: Params) -> bool:
        f = self.direct_feedthrough
        return bool(f(p) if callable(f) else f)

    # --- behaviour ---------------------------------------------------------------------
    def validate(self, p: Params) -> Iterable[tuple[str, str, str]]:
        """Checks that relate parameters: yields (param name, what is wrong, how to fix)."""
        return ()

    def prepare(self, p: Params) -> Params:
        return p

    def initial_state(self, p: Params) -> np.ndarray:
        return np.zeros(self.state_size(p))

    def output(self, t, x, u, p):
        raise NotImplementedError

    def derivative(self, t, x, u, p):
        raise NotImplementedError(f"{self.type_name} has continuous states but no derivative")

    def update(self, t, x, u, p):
        raise NotImplementedError(f"{self.type_name} is sampled but has no update")

    def breakpoints(self, p: Params, stop: float) -> Iterable[float]:
        return ()

    def switches(self, p: Params) -> bool:
        """Whether the output (or the derivative) jumps with the inputs or the state where the solver
        meets it inside its steps (a sign, a comparison): the blocks a chatter warning names."""
        return False

    def time_delay(self, p: Params):
        """The time by which the output repeats the input (a transport delay), or None; the
        engine lands steps on the diagram's discontinuities that many seconds later too."""
        return None

    def kernel(self, p: Params, w=None):
        """This block's Kernel for parameters p, its values written by the literal writer w
        (gflow.codegen.literals), or None: it is called through its methods."""
        return None

    def vector_valued(self, p: Params) -> bool:
        """True when an output carries a vector (state_space with q > 1): blocks it feeds keep their methods."""
        return False

    def linearize(self, p: Params):
        """(A, B, C, D) of the block about its operating point (linear blocks: exact).

        For a sampled block they are discrete-time, x[k+1] = A x[k] + B u[k], at the period
        `timing(p)[0]`; a fifth item, that period, may follow.
        """
        raise NotImplementedError(f"{self.type_name} cannot be linearized")

    def hardware_io(self, p: Params):
        """The IODecl of a hardware block (gflow/iodecl.py): what it asks of its device; None otherwise."""
        return None

    def linear_how(self, p: Params) -> str:
        """How `linearize` models the block, as linear analysis reports it."""
        return "exact"

    # --- what the tools around the engine ask (drawing, tuning) -----------------------------
    def icon(self, p: Params) -> Icon:
        """How `gflow draw` shows the block; by default a box listing the parameters that differ
        from their defaults (at most ICON_PARAM_ROWS of them)."""
        rows = []
        for decl in self.params:
            v = p.get(decl.name)
            if v is None or _is_default(decl, v):
                continue
            shown = decl.type.show(v)
            if len(shown) > ICON_VALUE_CHARS:
                shown = shown[:ICON_VALUE_CHARS - 2] + "…"
            rows.append(text(f"{decl.name} {shown}".replace("-", MINUS)))
            if len(rows) == ICON_PARAM_ROWS:
                break
        return Icon(tuple(rows))

    def output_limits(self, p: Params) -> Limits | None:
        """The range the block clips its output to, or None when it does not clip it."""
        return None

    def input_signs(self, p: Params) -> tuple[int, ...] | None:
        """+1 or -1 for each input of a block that adds its inputs (a sum), else None."""
        return None

    def setpoint_input(self, p: Params) -> int | None:
        """The input taking a loop's set point when the block reads set point and measurement
        apart (a controller with set-point weighting), else None."""
        return None


def _is_default(decl: Param, v: Any) -> bool:
    if decl.required or decl.default is None:
        return False
    try:
        default = decl.type.convert(decl.default)
    except (ValueError, TypeError):
        return False
    if isinstance(v, str) or isinstance(default, str):
        return v == default
    return np.shape(v) == np.shape(default) and bool(np.all(np.asarray(v) == np.asarray(default)))


def convert_params(cls: type[Block], raw: dict[str, Any],
                   known: dict[str, Any] | None = None) -> tuple[Params, list[tuple[str, str]]]:
    """Defaults filled and values converted; returns (params, [(name, problem)]). known: values
    converted and checked before (taken as they are)."""
    values: dict[str, Any] = {}
    problems: list[tuple[str, str]] = []
    known = known or {}
    for decl in cls.params:
        if decl.name in known:
            values[decl.name] = known[decl.name]
        elif decl.name in raw:
            try:
                values[decl.name] = decl.convert(raw[decl.name])
            except ParamTypeError as e:
                problems.append((decl.name, str(e)))
                values[decl.name] = None
        elif decl.required:
            problems.append((decl.name, "required"))
            values[decl.name] = None
        else:
            values[decl.name] = decl.type.convert(decl.default) if decl.default is not None else None
    return Params(**values), problems


@dataclass
class BlockInfo:
    """Everything the plan needs about one block instance, resolved from its declaration."""

    name: str
    block: Block
    params: Params
    inputs: tuple[Port, ...]
    outputs: tuple[Port, ...]
    n_states: int
    timing: Any
    feedthrough: bool
    x0: np.ndarray = field(default_factory=lambda: np.zeros(0))
    n_modes: int = 0
    m0: np.ndarray = field(default_factory=lambda: np.zeros(0))


def instantiate(name: str, cls: type[Block], params: Params) -> BlockInfo:
    """Prepare a block whose parameters passed their checks."""
    block = cls()
    p = block.prepare(params)
    n = block.state_size(p)
    x0 = np.asarray(block.initial_state(p), dtype=float).reshape(-1) if n else np.zeros(0)
    timing = block.timing(p)
    n_m = block.mode_count(p) if timing is None and n else 0
    m0 = np.asarray(block.initial_modes(p), dtype=float).reshape(-1) if n_m else np.zeros(0)
    return BlockInfo(name, block, p, tuple(block.input_ports(p)), tuple(block.output_ports(p)),
                     n, timing, block.feedthrough(p), x0, n_m, m0)
