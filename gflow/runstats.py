"""Run statistics: what a simulation counted (steps, rejections, evaluations, hits, switches), recorded by the loop as it goes, and the run's summary."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .errors import SolverError

MAX_MIN_STEP_TIMES = 20  # how many times of steps forced at min_step the summary lists
# the summary warns of a switch met again and again (chatter) after this many tiny or rejected steps
CHATTER = 1000
CHATTER_SHARE = 0.1  # ... and at least this share of the steps (not the few after each of many sample hits)
# a tiny step: shorter than TINY_STEP of the run's span and than COLLAPSED of the longest step the
# run took so far (a stiff loop's steps are small but alike, not collapsed)
TINY_STEP = 1e-6
COLLAPSED = 1e-4
# a run stops, stuck on a switch (E311), after this many tiny steps in a row where the diagram
# has blocks that switch inside steps (as Simulink stops on consecutive zero crossings)
STUCK_STEPS = 20_000


@dataclass
class RunStats:
    """The counts of one run. The loop calls the record_* methods; summary() says it in lines.

        stats = RunStats(solver="rk45")
        stats.watch_steps(span=2.0, adaptive=True)   # tiny steps: shorter than TINY_STEP * span
        stats.record_step(t_new, h, switching)       # each accepted step
        print(stats.summary())
    """

    solver: str = ""
    steps: int = 0
    rejected: int = 0
    nfev: int = 0
    min_step_used: float = math.inf
    max_step_used: float = 0.0
    forced_at_min_step: int = 0
    forced_times: list = field(default_factory=list)
    sample_hits: int = 0
    wall_s: float = 0.0
    failed_variants: dict = field(default_factory=dict)  # a batch: variant (column) -> time it went NaN/Inf
    last_rejected_t: float = math.nan  # where the latest rejected step began
    tiny_steps: int = 0                 # accepted tiny steps (adaptive solvers): see TINY_STEP
    switching: list = field(default_factory=list)  # 'name (type)' of the blocks that switch (Block.switches)
    chatter_t: float = math.nan         # where the CHATTER-th of them ended
    switches_located: int = 0           # steps ended where a mode switched inside them (variable step)
    warnings: list = field(default_factory=list)  # lines the summary adds (e.g. a log grid raised to the step)
    span: float = 0.0                   # the run's length, s
    tiny_limit: float = 0.0             # a step shorter than this may be tiny (0: none is, fixed step)
    tiny_run: int = 0                   # tiny steps in a row; -1: no block switches, the run is never stuck
    backend: str = ""                   # the loop that ran: "c" or "python" (gflow.native.segment)
    loops: list = field(default_factory=list)  # gflow.algebraic.LoopCounts of each algebraic loop solved

    def watch_loops(self, solvers) -> None:
        """Count the algebraic loops' solves and Newton iterations here (solvers: the system's LOOPS, or None)."""
        if solvers is not None:
            solvers.reset(self.loops.append)

    def watch_steps(self, span: float, adaptive: bool) -> None:
        """Count tiny steps of an adaptive run over span seconds (a fixed-step run has none)."""
        self.span = span
        self.tiny_limit = TINY_STEP * span if adaptive else 0.0

    def record_evaluations(self, n: int) -> None:
        self.nfev += n

    def record_hit(self) -> None:
        """One instant at which sampled blocks were updated."""
        self.sample_hits += 1

    def record_rejection(self, t: float) -> None:
        """A trial step from t rejected (its error above tolerance, or NaN)."""
        self.rejected += 1
        self.last_rejected_t = t

    def record_forced(self, t: float) -> None:
        """A step ending at t accepted at min_step with its error above tolerance (LabVIEW's behaviour)."""
        self.forced_at_min_step += 1
        if len(self.forced_times) < MAX_MIN_STEP_TIMES:
            self.forced_times.append(t)

    def record_switch(self) -> None:
        """A step ended where a mode switched inside it."""
        self.switches_located += 1

    def record_failed_variant(self, k: int, t: float) -> None:
        """Variant k of a batch went NaN/Inf at t."""
        self.failed_variants[k] = t

    def record_step(self, t_new: float, h: float, switching) -> None:
        """An accepted step of length h ending at t_new: its length, and whether it was tiny.

        After STUCK_STEPS tiny steps in a row, switching() names the blocks that switch inside
        steps; when there are some the run is stuck on one of them: SolverError E311.
        """
        self.steps += 1
        if h < self.tiny_limit and h < COLLAPSED * self.max_step_used:
            self.tiny_steps += 1
            if self.tiny_steps == CHATTER:
                self.chatter_t = t_new
            if self.tiny_run >= 0:
                self.tiny_run += 1
                if self.tiny_run >= STUCK_STEPS:
                    self.switching = self.switching or switching()
                    if self.switching:
                        raise self.stuck(t_new, h)
                    self.tiny_run = -1
        elif self.tiny_run > 0:
            self.tiny_run = 0
        if h < self.min_step_used:
            self.min_step_used = h
        if h > self.max_step_used:
            self.max_step_used = h

    def name_switching(self, switching) -> None:
        """When the summary warns of chatter, the blocks it names: switching() lists them (found only then)."""
        if not self.switching and self.chatter():
            self.switching = switching()

    def stuck(self, t: float, h: float) -> SolverError:
        """The error of a run stuck on a switch at t (the last step h): E311, with the fixes."""
        more = ", ..." if len(self.switching) > 5 else ""
        span = self.span
        return SolverError(
            f"the solver is stuck on a switch: {STUCK_STEPS:,} steps in a row shorter than {TINY_STEP:g} of the "
            f"run's span and {COLLAPSED:g} of its longest step (the last {h:.3g} s, the longest "
            f"{self.max_step_used:.3g} s); the solution "
            f"slides along or sticks on a discontinuity of {', '.join(self.switching[:5])}{more}, which every step "
            "across must be tiny to resolve. Fix: give the switch a smooth or a held form (coulomb_friction's "
            "threshold, the block behind a zero_order_hold), use a fixed-step solver, or set a min_step the run "
            f"may take (e.g. --min-step {max(span * 1e-5, 1e-9):.1g}: steps at min_step are accepted and counted)",
            t=t, code="E311")

    def chatter(self) -> str:
        """'' or the warning that steps collapsed on a switch (chatter), with where it began."""
        if self.tiny_steps >= max(CHATTER, CHATTER_SHARE * self.steps):
            what = (f"{self.tiny_steps} steps shorter than {TINY_STEP:g} of the run's span and {COLLAPSED:g} "
                    f"of its longest step (the {CHATTER}th at t = {self.chatter_t:.6g} s)")
        elif self.rejected > max(self.steps, CHATTER):
            what = f"more steps rejected than accepted (the last at t = {self.last_rejected_t:.6g} s)"
        else:
            return ""
        where = ""
        if self.switching:
            more = ", ..." if len(self.switching) > 5 else ""
            where = f" (blocks that switch: {', '.join(self.switching[:5])}{more})"
        return (f"warning: {what}: the solution keeps meeting a switch{where}, one it slides along or sticks on "
                "(dry friction, a clamp, a sign or comparison in a loop); see the block's doc, or docs/format.md "
                "(Semantics, switches)")

    def summary(self) -> str:
        """The run in a line (solver, steps, rejections, evaluations, step range, hits, wall time), then
        a line for each thing worth knowing: switches located, steps forced at min_step, algebraic loops
        solved, chatter, warnings."""
        steps = (f"step {self.min_step_used:.3g}..{self.max_step_used:.3g} s" if self.steps else "no step taken")
        s = (f"solver {self.solver}: {self.steps} steps, {self.rejected} rejected, "
             f"{self.nfev} derivative evaluations, {steps}, "
             f"{self.sample_hits} sample hits, {self.wall_s:.3f} s wall")
        if self.switches_located:
            n = self.switches_located
            s += (f"\n  {n} mode switches located inside steps (each ended its step there)" if n > 1 else
                  "\n  1 mode switch located inside a step (it ended the step there)")
        if self.forced_at_min_step:
            times = ", ".join(f"{t:.4g}" for t in self.forced_times[:5])
            more = "" if len(self.forced_times) <= 5 else ", ..."
            s += (f"\n  warning: {self.forced_at_min_step} steps accepted at min_step with the error above "
                  f"tolerance (at t = {times}{more} s): loosen rtol/atol or lower min_step")
        s += "".join(f"\n  {c.line()}" for c in self.loops)
        chatter = self.chatter()
        s += f"\n  {chatter}" if chatter else ""
        return s + "".join(f"\n  {w}" for w in self.warnings)
