"""Mode location: the modes (a clamp, a relay's state) held over each step, and where one switches inside a step."""

from __future__ import annotations

# locating a mode switch inside a step: the bisection's resolution, as a share of the step
SWITCH_RESOLUTION = 1e-9
# a switch this early in a step that began with a switch: the trajectory slides along the
# switching surface; the step keeps its mode (held, as without location) instead of ending
SLIDING_SHARE = 1e-2


class ModeLocator:
    """The modes of a compiled system: set at each step's start, and checked at its end.

        modes = ModeLocator(system, adaptive=tab.adaptive, tol=tol)
        changed = modes.at_events(t, x, fresh)   # set the modes held over the step ahead
        t_sw = modes.switch_in(step, h)          # a DenseStep just taken: where it should end, or None

    Variable-step solvers end a step where a mode switches inside it (Simulink's zero-crossing
    location): just past the switch, bisected on the step's dense output. A switch very early
    in a step that itself began with a switch (SLIDING_SHARE of the step) is the trajectory
    sliding along the switching surface: that step keeps its mode rather than end there.
    Fixed-step solvers hold the modes over each step (check is None).
    """

    def __init__(self, system, *, adaptive: bool, tol: float):
        self.update = system.mode_update  # None without modes
        self.check = system.mode_check if adaptive else None
        self.tol = tol
        self.changed = False  # the modes changed at the start of the step ahead
        self.checked = False  # check found no switch at the end of the step just taken

    def at_events(self, t: float, x, fresh: bool) -> bool:
        """Set the modes at t; whether they changed. Not fresh (no hit nor MAJOR update since the
        end of a step that check found without a switch): they are as they were."""
        self.changed = False if self.checked and not fresh else self.update(t, x)
        self.checked = False
        return self.changed

    def switch_in(self, step, h: float) -> float | None:
        """Where the step just taken (a DenseStep, trial length h) should end: just past a mode
        switch inside it, or None (no switch; one at its end; a slide)."""
        if not self.check(step.t1, step.x1):
            self.checked = True
            return None
        t_sw = locate_switch(self.check, step, self.tol)
        if t_sw < step.t1 - self.tol and not (self.changed and t_sw - step.t0 < SLIDING_SHARE * h):
            return t_sw
        return None


def locate_switch(check, step, tol: float) -> float:
    """A time just past a switch inside the step (a DenseStep): where check (a mode would change)
    turns true on the step's dense output (false at its start, true at its end), bisected to
    SWITCH_RESOLUTION of the step. Of several switches inside one step it finds one, usually the first."""
    lo, hi = step.t0, step.t1
    res = max(tol, SWITCH_RESOLUTION * (hi - lo))
    while hi - lo > res:
        mid = 0.5 * (lo + hi)
        if check(mid, step.at(mid)):
            hi = mid
        else:
            lo = mid
    return hi


def switching_blocks(plan) -> list[str]:
    """'name (type)' of the blocks that may switch inside a solver step: Block.switches, and fed
    by a signal that changes inside steps. A switch that is sampled, or fed only by sampled
    blocks (directly or through blocks that inherit their rates: plan.inherited), waits for a
    hit; one fed by a block updated once a step (MAJOR) does not, as a delay's or a rate
    limiter's output moves inside the step."""
    atoms = plan.checked.atoms
    held = {i for i in range(len(atoms)) if plan.kind(i) == "discrete"} | set(plan.inherited)
    return [f"{a.info.name} ({a.info.block.type_name})" for i, a in enumerate(atoms)
            if i not in held and a.info.block.switches(a.info.params)
            and not (a.drivers and all(d is not None and d[0] in held for d in a.drivers))]
