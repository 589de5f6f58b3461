"""Simulation settings: the `simulation:` section and its command-line overrides, checked."""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any

from .errors import NOWHERE, DiagnosticSink, Pos, did_you_mean
from .loader import INVALID
from .model import Diagram, Value
from .params import ParamTypeError, to_float
from .solvers import SOLVERS

ADAPTIVE_ONLY = ("min_step", "max_step", "rtol", "atol")
DEFAULT_FIXED_STEP_S = 1e-3
DEFAULT_OUTPUT_POINTS = 1000   # adaptive runs without output_step log this many intervals
MIN_STEP_FRACTION = 1e-12      # default min_step, as a fraction of max(span, 1 s)
MAX_STEP_FRACTION = 1 / 50     # default max_step, as a fraction of the span
COMMAND_LINE = Pos("<command line>")
ALGEBRAIC_LOOPS = ("solve", "warn", "error")  # what a loop of direct-feedthrough blocks gets
DISCRETIZE = ("tustin", "zoh", "backward_euler")  # --target deployed: continuous blocks made discrete (gflow.deploy)


@dataclass
class SimSettings:
    stop: float = 10.0
    start: float = 0.0
    solver: str = "rk45"
    step: float | None = None          # fixed step; adaptive: first step (None: automatic)
    min_step: float | None = None      # adaptive only (None: 1e-12 * span)
    max_step: float | None = None      # adaptive only (None: span / 50)
    rtol: float = 1e-3
    atol: float = 1e-6
    output_step: float | None = None   # logging grid (None: step)
    algebraic_loops: str = field(default="solve", metadata={"doc": (  # ALGEBRAIC_LOOPS (gflow.algebraic)
        "a loop of direct-feedthrough blocks: solve (Newton's method at each evaluation, noted in the "
        "run's summary), warn (solve, and warn at check time) or error (refuse the diagram, E201)")})
    discretize: str = field(default="tustin", metadata={"doc": (  # DISCRETIZE (gflow.deploy.discretize)
        "--target deployed: how the continuous blocks of the chip's part are made discrete at its tick: "
        "tustin, zoh or backward_euler")})

    @property
    def tableau(self):
        return SOLVERS[self.solver]

    def resolved(self) -> "SimSettings":
        """A copy with the automatic values filled in."""
        s = replace(self)
        span = s.stop - s.start
        if not s.tableau.adaptive:
            s.step = s.step or min(DEFAULT_FIXED_STEP_S, span / 10)
        else:
            s.max_step = s.max_step or span * MAX_STEP_FRACTION
            s.min_step = s.min_step if s.min_step is not None else MIN_STEP_FRACTION * max(span, 1.0)
            if s.step is not None:
                s.step = min(max(s.step, s.min_step), s.max_step)
        if s.output_step is None:
            s.output_step = s.step if s.step else min(span / DEFAULT_OUTPUT_POINTS, s.max_step)
        elif not s.tableau.adaptive and s.output_step < s.step:
            s.output_step = s.step  # a fixed-step run logs on its step grid (as Simulink's): log_grid_warning
        return s


def log_grid_warning(given: SimSettings, resolved: SimSettings) -> str:
    """'' or the summary's warning that a fixed-step run logs on its step grid, not on a finer output_step."""
    if given.output_step is None or resolved.tableau.adaptive or resolved.output_step == given.output_step:
        return ""
    return (f"warning: output_step {given.output_step:g} s is finer than the fixed step {resolved.step:g} s of "
            f"{resolved.solver}: logged on the step grid, every {resolved.output_step:g} s; for a finer log "
            "lower step (or choose a variable-step solver, which logs between its steps)")


KEYS = tuple(f.name for f in fields(SimSettings))


def _key_pos(v: Value) -> Pos:
    return getattr(v, "key_pos", None) or v.pos


def check_settings(diagram: Diagram, sink: DiagnosticSink, overrides: dict[str, Any]) -> SimSettings:
    """Settings from the file, overridden by the command line; every mistake reported."""
    entries: dict[str, Value] = dict(diagram.simulation)
    from_cli = set()
    for k, v in overrides.items():
        if v is not None:
            entries[k] = Value(v, COMMAND_LINE)
            from_cli.add(k)
    sec = diagram.section_pos.get("simulation", diagram.pos)
    s = _check_entries(entries, sink, sec)
    tab = SOLVERS[s.solver]
    if not tab.adaptive:
        why = f"{', '.join(ADAPTIVE_ONLY)} control variable-step solvers ({', '.join(adaptive_solvers())})"
        given = [k for k in ADAPTIVE_ONLY if k in entries]
        # the file was written for another solver: running it with --solver rk4 is legitimate
        ignored = [k for k in given if "solver" in from_cli and k not in from_cli]
        if ignored:
            names = ", ".join(f"'{k}'" for k in ignored)
            sink.warning(min(_key_pos(entries[k]) for k in ignored), "W122",
                         f"{names} {'is' if len(ignored) == 1 else 'are'} ignored by the fixed-step solver "
                         f"'{s.solver}' chosen on the command line", why=why, fix="nothing: the file keeps them "
                         "for the solver it names")
        for k in given:
            if k not in ignored:
                sink.error(_key_pos(entries[k]), "E122", f"'{k}' does not apply to the fixed-step solver '{s.solver}'",
                           why=why, fix=f"remove '{k}', or choose solver: {' or '.join(adaptive_solvers())}")
    return s


def adaptive_solvers() -> list[str]:
    return [n for n, t in SOLVERS.items() if t.adaptive]


def _check_entries(entries: dict[str, Value], sink: DiagnosticSink, sec: Pos) -> SimSettings:
    s = SimSettings()
    for k, v in entries.items():
        if k not in KEYS:
            sink.error(_key_pos(v), "E121", f"unknown simulation setting '{k}'",
                       why="settings: " + ", ".join(KEYS),
                       fix=did_you_mean(k, KEYS) or f"remove '{k}'")
            continue
        if v.value is INVALID:
            continue  # unreadable: the loader said why
        if k == "algebraic_loops":
            if v.value not in ALGEBRAIC_LOOPS:
                sink.error(v.pos, "E123", f"bad value for simulation setting 'algebraic_loops': {v.value!r}",
                           why="solve (Newton's method at each evaluation, a note in the run's summary), warn "
                               "(solve, with a warning) or error (refuse the diagram, E201)",
                           fix=did_you_mean(str(v.value), ALGEBRAIC_LOOPS) or "write solve, warn or error")
                continue
            s.algebraic_loops = v.value
            continue
        if k == "discretize":
            if v.value not in DISCRETIZE:
                sink.error(v.pos, "E123", f"bad value for simulation setting 'discretize': {v.value!r}",
                           why="--target deployed discretizes continuous blocks by tustin (the default), zoh or "
                               "backward_euler", fix=did_you_mean(str(v.value), DISCRETIZE) or "write tustin")
                continue
            s.discretize = v.value
            continue
        if k == "solver":
            name = str(v.value)
            if name not in SOLVERS:
                sink.error(v.pos, "E120", f"unknown solver '{name}'",
                           why="solvers: " + ", ".join(SOLVERS),
                           fix=did_you_mean(name, SOLVERS) or "choose one of: " + ", ".join(SOLVERS))
                continue
            s.solver = name
            continue
        if v.value is None and k in ("step", "min_step", "max_step", "output_step"):
            continue  # null: automatic
        try:
            value = to_float(v.value)
        except ParamTypeError as e:
            sink.error(v.pos, "E123", f"bad value for simulation setting '{k}': {e}",
                       why=f"'{k}' is a number" + ("" if k in ("rtol", "atol") else " in seconds"),
                       fix="write a number in seconds, e.g. 1.0e-3" if k not in ("rtol", "atol")
                       else "write a positive number such as 1.0e-6")
            continue
        if value != value or value in (float("inf"), float("-inf")):
            sink.error(v.pos, "E123", f"simulation setting '{k}' must be a finite number; got {value}",
                       fix=f"write a finite {k}")
            continue
        if k != "start" and not value > 0:
            sink.error(v.pos, "E123", f"simulation setting '{k}' must be > 0; got {value:g}",
                       why="times, steps and tolerances are positive" if k != "stop" else
                           "a run goes from start (default 0) to stop",
                       fix=f"write a positive {k}")
            continue
        setattr(s, k, value)
    if s.stop <= s.start:
        where = entries["stop"].pos if "stop" in entries else entries["start"].pos if "start" in entries else sec
        sink.error(where, "E123", f"stop time {s.stop:g} s is not after start {s.start:g} s",
                   fix="make 'stop' larger than 'start'")
    if SOLVERS[s.solver].adaptive and s.min_step and s.max_step and s.min_step > s.max_step:
        sink.error(entries["min_step"].pos, "E123",
                   f"min_step {s.min_step:g} s is larger than max_step {s.max_step:g} s",
                   fix="make min_step <= max_step")
    return s


def replace_settings(base: SimSettings, **overrides) -> SimSettings:
    """base with overrides (None: keep), checked as the `simulation:` section is; raises DiagramError."""
    sink = DiagnosticSink()
    entries = {f.name: Value(getattr(base, f.name), NOWHERE) for f in fields(SimSettings)
               if getattr(base, f.name) is not None}
    where = Pos("<run settings>")
    for k, v in overrides.items():
        if v is not None:
            entries[k] = Value(v, where)
    s = _check_entries(entries, sink, where)
    sink.raise_if_errors()
    return s
