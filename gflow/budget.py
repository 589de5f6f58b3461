"""The work a run will do, estimated before it starts: steps, logged values, state size; refused past the limits.

    diags = work_diagnostics(plan, settings)          # [] when the run is within the limits
    refuse_work(plan, settings, force=args.force)     # raises DiagramError (exit 2) otherwise

The estimates are lower bounds (an adaptive solver may take more steps than span/max_step),
so a run refused would certainly pass the limit; StepGuard ends one that passes the step limit
while running. `force=True` (`--force` on the command line) runs it anyway, except what
cannot be run at all: a count too large to be a number of steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import Diagnostic, DiagramError, Pos, SolverError

MAX_STEPS = 50_000_000          # solver steps (or sample hits) of one run
MAX_LOG_VALUES = 10_000_000     # logged values: rows times (1 + logged signals); ~50 bytes each while running
MAX_STATES = 1_000_000          # continuous plus discrete states
COUNTABLE = 2.0**62             # a count past this cannot be run, --force or not


@dataclass(frozen=True)
class Work:
    """A run's estimated size; steps_by says what sets the step count: a setting or a rate's blocks."""

    steps: float
    steps_by: str
    steps_key: str                      # the setting that sets it: step, max_step, output_step
    steps_rate: tuple | None            # or the (period, offset) of a sample rate
    rows: float
    values: float
    states: int


def estimate(plan, settings) -> Work:
    """The lower bounds of a run's steps, logged rows and values, and its state size."""
    s = settings.resolved()
    span = s.stop - s.start
    key = "max_step" if s.tableau.adaptive else "step"
    steps, rate = span / getattr(s, key), None
    by = f"span {span:g} s / {key} {getattr(s, key):g} s"
    rows = span / s.output_step
    rows = math.floor(rows) + 1 if rows < COUNTABLE else rows
    if not s.tableau.adaptive and s.output_step < s.step:
        steps, key = rows - 1, "output_step"
        by = f"span {span:g} s / output_step {s.output_step:g} s: fixed-step solvers step onto it"
    for T, off in plan.rates:
        hits = (s.stop - max(s.start, off)) / T if off < s.stop else 0.0
        if hits > steps:
            steps, rate = hits, (T, off)
            by = f"span {span:g} s / sample_time {T:g} s of {_rate_blocks(plan, rate)}"
    values = rows * (1 + len(plan.checked.log))
    return Work(steps, by, key, rate, rows, values, plan.n_x + plan.n_z)


def _rate_blocks(plan, rate) -> str:
    names = [plan.checked.atoms[i].info.name for i in plan.rate_blocks.get(rate, ())]
    return ", ".join(f"'{n}'" for n in names[:3]) + (" ..." if len(names) > 3 else "") or "a block"


def _setting_pos(plan, *keys) -> Pos:
    d = plan.checked.diagram
    for k in keys:
        e = d.simulation.get(k)
        if e is not None:
            return getattr(e, "key_pos", None) or e.pos
    return d.section_pos.get("simulation", d.pos)


def _rate_pos(plan, rate) -> Pos:
    for i in plan.rate_blocks.get(rate, ()):
        spec = plan.checked.atoms[i].spec
        e = spec.params.get("sample_time")
        return e.pos if e is not None else spec.pos
    return _setting_pos(plan)


def work_diagnostics(plan, settings, *, force: bool = False) -> list[Diagnostic]:
    """E150 (steps), E151 (log), E152 (states) for a run past the limits; with force only the uncountable."""
    w = estimate(plan, settings)
    out = []
    force_fix = "; or run it anyway with --force (the Python API: force=True)"

    def add(pos, code, what, why, fix, countable):
        if not (force and countable):
            out.append(Diagnostic(pos, code, what, why, fix + (force_fix if countable else "")))

    if w.steps > MAX_STEPS:
        pos = _rate_pos(plan, w.steps_rate) if w.steps_rate else _setting_pos(plan, w.steps_key, "stop")
        add(pos, "E150", f"the run would take {_at_least(w.steps)} steps ({w.steps_by})",
            f"gflow runs at most {MAX_STEPS:,} steps (docs/format.md, Limits): at a few microseconds a step "
            "this one would not finish", "lower 'stop', or raise the step (step, max_step, sample_time) it "
            "names", w.steps < COUNTABLE)
    if w.values > MAX_LOG_VALUES:
        add(_setting_pos(plan, "output_step", "step", "stop"), "E151",
            f"the run would log {_at_least(w.values)} values ({_count(w.rows)} times x "
            f"{1 + len(plan.checked.log)} columns)",
            f"gflow logs at most {MAX_LOG_VALUES:,} values (docs/format.md, Limits)",
            "raise 'output_step', lower 'stop', or log fewer signals (log: [...])", w.rows < COUNTABLE)
    if w.states > MAX_STATES:
        big = max(plan.checked.atoms, key=lambda a: a.info.n_states)
        add(big.spec.pos, "E152", f"the diagram has {w.states:,} states; block '{big.info.name}' "
                                  f"({big.spec.type}) alone {big.info.n_states:,}",
            f"gflow runs at most {MAX_STATES:,} states (docs/format.md, Limits)",
            f"check the parameters that size '{big.info.name}'", True)
    return out


def _at_least(n: float) -> str:
    return _count(n) if not math.isfinite(n) else "at least " + _count(n)


def _count(n: float) -> str:
    return "more than 10^308" if not math.isfinite(n) else f"{n:,.0f}" if n < 1e9 else f"{n:.3g}"


class StepGuard:
    """A progress(t, stats) callback that ends a run past MAX_STEPS steps, accepted and rejected:
    the estimate is a lower bound, and a stiff or chattering system takes far more. The run
    ends with E150 and keeps what it logged; force lets it go on."""

    GUARD_STEPS = 1 << 16   # at most this many steps between two checks with no progress to report

    def __init__(self, progress=None, *, force: bool = False):
        self.progress, self.force = progress, force

    @property
    def every(self) -> int | None:
        """How often it needs calling, in accepted steps (None: as often as the loop reports progress);
        a loop that runs its steps in C returns to Python this often (gflow.native.segment). Alone,
        a 64th of the limit: a run stops within 2 % past it."""
        if self.progress is not None:
            return None
        return max(1, min(self.GUARD_STEPS, MAX_STEPS // 64))

    def __call__(self, t, stats):
        n = stats.steps + stats.rejected
        if n > MAX_STEPS and not self.force:
            raise SolverError(f"the run took {n:,} steps, more than gflow runs ({MAX_STEPS:,}: docs/format.md, "
                              "Limits); its steps are far shorter than its settings allow: a stiff or chattering "
                              "system? Try solver rosenbrock23, a larger min_step, or run it anyway with --force",
                              t=t, code="E150")
        if self.progress is not None:
            self.progress(t, stats)


def refuse_work(plan, settings, *, force: bool = False) -> None:
    """Raise DiagramError when a run of plan with settings passes a limit (see work_diagnostics)."""
    diags = work_diagnostics(plan, settings, force=force)
    if diags:
        raise DiagramError(diags)
