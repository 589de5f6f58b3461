"""The event clock: the instants a simulation's steps must end on (sample hits, the sources' breakpoints, the logging grid)."""

from __future__ import annotations

import math

import numpy as np

from .samplegrid import SampleGrid

DELAY_ECHOES = 8  # how many delays later a discontinuity is still landed on (it smooths by one order each time)
MAX_ECHOED_HITS = 100_000  # sample hits whose echoes through delays are landed on (a long run: none)


def time_tol(span: float) -> float:
    """The loop's time tolerance for a run over span seconds: an event this close to a step's end is landed on."""
    return 1e-12 * max(1.0, span) * 8


class LogGrid:
    """The logging instants t0 + k dt (k = 0, 1, ..., each from its index) and the stop time when the grid misses it.

    `next_t` is the next instant still to log (inf when all are logged); advance() moves past it.
    """

    def __init__(self, t0: float, tf: float, dt: float, tol: float):
        self.t0, self.tf, self.dt = t0, tf, dt
        self.n_grid = int(math.floor((tf - t0) / dt * (1 + 1e-12) + 1e-9))
        self.n = self.n_grid + 1 + (1 if (t0 + self.n_grid * dt) < tf - tol else 0)
        self.k = 0
        self.next_t = self.time(0)

    def time(self, k: int) -> float:
        return self.t0 + k * self.dt if k <= self.n_grid else self.tf

    def advance(self) -> None:
        self.k += 1
        self.next_t = self.time(self.k) if self.k < self.n else math.inf


class EventClock:
    """Where the next step must end: the next sample hit of every rate, breakpoint, or (fixed step) logging instant.

        clock = EventClock(plan.rates, breakpoints, LogGrid(t0, tf, dt, tol), t0, tol, log_ends_steps=fixed_step)
        due = clock.due(t)                 # the rates hit at t (their next hits are then the following ones)
        clock.pass_breakpoints(t)          # True when t is on (or past) a breakpoint
        t_event = clock.next_event(t_end)  # the earliest of those instants, and t_end
        t_cap = clock.cap(t_new)           # a step ending on a breakpoint integrates the value before it

    Each rate's hits come from its SampleGrid (offset + k T, from k); hit k is due at t when t
    is that hit to the grid's tolerance.
    """

    def __init__(self, rates, breakpoints: list[float], log: LogGrid, t0: float, tol: float, *,
                 log_ends_steps: bool):
        self.rates = list(rates)
        self.grids = [SampleGrid(T, off) for T, off in self.rates]
        self.k = [g.first_index(t0) for g in self.grids]
        self.bps = breakpoints
        self.bi = 0
        self.next_bp = breakpoints[0] if breakpoints else math.inf
        self.log = log
        self.tol = tol
        self.log_ends_steps = log_ends_steps
        self.next_hit = self._next_hit()

    def _next_hit(self) -> float:
        return min((g.time(k) for g, k in zip(self.grids, self.k)), default=math.inf)

    def due(self, t: float) -> frozenset:
        """The rates (period, offset) whose next hit is t; each then waits for its following hit."""
        if not self.grids:
            return frozenset()
        hit = []
        for n, (g, k) in enumerate(zip(self.grids, self.k)):
            if g.matches(k, t):
                hit.append(self.rates[n])
                self.k[n] = k + 1
        if hit:
            self.next_hit = self._next_hit()
        return frozenset(hit)

    def pass_breakpoints(self, t: float) -> bool:
        """Move past the breakpoints at or before t (to the tolerance); whether there were any."""
        passed = False
        while self.next_bp <= t + self.tol:
            self.bi += 1
            self.next_bp = self.bps[self.bi] if self.bi < len(self.bps) else math.inf
            passed = True
        return passed

    def next_event(self, t_end: float) -> float:
        """The earliest of the next sample hit, breakpoint, logging instant (fixed step) and t_end."""
        t_event = self.next_hit
        if self.next_bp < t_event:
            t_event = self.next_bp
        if t_end < t_event:
            t_event = t_end
        if self.log_ends_steps and self.log.next_t < t_event:
            t_event = self.log.next_t
        return t_event

    def cap(self, t_new: float) -> float:
        """For a step that ends on an event at t_new: the instant just before it when it is a breakpoint
        (the step's stages integrate the source's value before its jump), else inf."""
        return math.nextafter(t_new, -math.inf) if abs(t_new - self.next_bp) <= self.tol else math.inf


def collect_breakpoints(system, t0: float, tf: float) -> list[float]:
    """The sources' discontinuities in (t0, tf), and their echoes through transport delays.

    A delay repeats every jump of its input `delay` later, and its own start (its output
    leaves `initial` at t0 + delay): those instants are landed on too, a few delays deep. The
    jumps are the sources' breakpoints and the sample hits (a held signal jumps there), up
    to MAX_ECHOED_HITS of them.
    """
    pts = set()
    delays = []
    for a in system.plan.checked.atoms:
        for tb in a.info.block.breakpoints(a.info.params, tf):
            if t0 < tb < tf:
                pts.add(float(tb))
        d = a.info.block.time_delay(a.info.params)
        if d is not None:
            delays.extend(float(v) for v in np.ravel(d))
    if delays:
        hits = hit_times(system.plan.rates, t0, tf)
        seeds = sorted(pts | {float(t0)} | set(hits))
        for d in set(delays):
            for tb in seeds:
                te = tb
                for _ in range(DELAY_ECHOES):
                    te = echo(te, d)
                    if te >= tf:
                        break
                    pts.add(te)
    return sorted(pts)


def hit_times(rates, t0: float, tf: float) -> list[float]:
    """The sample hits in (t0, tf) of every rate, or [] when there are more than MAX_ECHOED_HITS."""
    grids = [SampleGrid(T, off) for T, off in rates]
    if not grids or sum(g.count(t0, tf) for g in grids) > MAX_ECHOED_HITS:
        return []
    return [th for g in grids for th in g.times(t0, tf) if t0 < th < tf]


def echo(tb: float, d: float) -> float:
    """The first float te with te - d >= tb: where a delay's output (reading t - d) passes the jump at tb.

    tb + d rounded may land an ulp off either way; the step ending just before te then still
    integrates the value before the jump, and the one from te the value after it.
    """
    te = tb + d
    while te - d < tb:
        te = math.nextafter(te, math.inf)
    while math.nextafter(te, -math.inf) - d >= tb:
        te = math.nextafter(te, -math.inf)
    return te
