"""The hybrid loop: continuous integration between sample hits, discrete updates at the hits.

Steps end exactly on sample hits (t_k = offset + k*T, computed from k), on the sources'
breakpoints (whose jump the next step integrates) and, for fixed-step solvers, on the
logging grid; variable-step solvers log through the method's dense output. Discrete
outputs are held between hits. A NaN/Inf or a block that raises ends the run with an
error naming the block and the time; Ctrl-C ends it early; either way the Result keeps
what was logged.
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass, field

import numpy as np

from .block import MAJOR
from .compile import CompiledSystem
from .errors import BlockRuntimeError, GflowError, SolverError
from .results import Result
from .settings import SimSettings
from .solvers import MIN_FACTOR, dense_output, error_norm, step_factor, stepper

MAX_MIN_STEP_TIMES = 20  # how many times of steps forced at min_step the summary lists


# the summary warns of a switch met again and again (chatter) after this many tiny or rejected steps
CHATTER = 1000
PROGRESS_STEPS = 2048  # accepted steps between two progress(t, stats) calls
CHATTER_SHARE = 0.1  # ... and at least this share of the steps (not the few after each of many sample hits)
# a tiny step: shorter than TINY_STEP of the run's span and than COLLAPSED of the longest step the
# run took so far (a stiff loop's steps are small but alike, not collapsed)
TINY_STEP = 1e-6
COLLAPSED = 1e-4
# a run stops, stuck on a switch (E311), after this many tiny steps in a row where the diagram
# has blocks that switch inside steps (as Simulink stops on consecutive zero crossings)
STUCK_STEPS = 20_000
# locating a mode switch inside a step: the bisection's resolution, as a share of the step
SWITCH_RESOLUTION = 1e-9
# a switch this early in a step that began with a switch: the trajectory slides along the
# switching surface; the step keeps its mode (held, as without location) instead of ending
SLIDING_SHARE = 1e-2


@dataclass
class RunStats:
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
        chatter = self.chatter()
        return s + (f"\n  {chatter}" if chatter else "")


def _time_tol(span: float) -> float:
    return 1e-12 * max(1.0, span) * 8


class _Clock:
    """Next sample hit of every rate, computed from the hit index k (never accumulated)."""

    def __init__(self, rates, t0: float, tol: float):
        self.rates = list(rates)
        self.k = []
        for T, off in self.rates:
            k = max(0, math.ceil((t0 - off) / T - 1e-9))
            self.k.append(k)
        self.tol = tol

    def next_time(self) -> float:
        if not self.rates:
            return math.inf
        return min(off + k * T for (T, off), k in zip(self.rates, self.k))

    def due(self, t: float) -> frozenset:
        hit = []
        for n, ((T, off), k) in enumerate(zip(self.rates, self.k)):
            if abs(off + k * T - t) <= self.tol:
                hit.append(self.rates[n])
                self.k[n] = k + 1
        return frozenset(hit)


DELAY_ECHOES = 8  # how many delays later a discontinuity is still landed on (it smooths by one order each time)


def collect_breakpoints(system: CompiledSystem, t0: float, tf: float) -> list[float]:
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
        hits = _hit_times(system.plan.rates, t0, tf)
        seeds = sorted(pts | {float(t0)} | set(hits))
        for d in set(delays):
            for tb in seeds:
                te = tb
                for _ in range(DELAY_ECHOES):
                    te = _echo(te, d)
                    if te >= tf:
                        break
                    pts.add(te)
    return sorted(pts)


MAX_ECHOED_HITS = 100_000  # sample hits whose echoes through delays are landed on (a long run: none)


def _hit_times(rates, t0: float, tf: float) -> list[float]:
    """The sample hits in (t0, tf) of every rate, or [] when there are more than MAX_ECHOED_HITS."""
    if not rates or sum((tf - t0) / T + 1 for T, _ in rates) > MAX_ECHOED_HITS:
        return []
    out = []
    for T, off in rates:
        k = max(0, math.ceil((t0 - off) / T))
        while off + k * T < tf:
            if off + k * T > t0:
                out.append(off + k * T)
            k += 1
    return out


def _echo(tb: float, d: float) -> float:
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


def _initial_step(rhs, t0, x, f0, tab, s: SimSettings, stats: RunStats) -> float:
    """The first step of an adaptive run: `step` when given, else Hairer's estimate (Solving
    ODEs I, II.4; scipy's select_initial_step), from f(t0, x0) and one more evaluation."""
    if s.step:
        return min(s.step, s.max_step)
    if x.size == 0:
        return s.max_step
    scale = s.atol + s.rtol * np.abs(x)
    d0 = float(np.sqrt(np.mean((x / scale) ** 2)))
    d1 = float(np.sqrt(np.mean((f0 / scale) ** 2)))
    h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
    h0 = min(h0, s.max_step)
    f1 = rhs(t0 + h0, x + h0 * f0)
    stats.nfev += 1
    d2 = float(np.sqrt(np.mean(((f1 - f0) / scale) ** 2))) / h0
    if not math.isfinite(d2):
        return float(max(min(h0, s.max_step), s.min_step))
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / (tab.err_order + 1))
    return float(min(max(min(100 * h0, h1), s.min_step), s.max_step))


_EVENTS = object()  # Simulation command: process the events at the current time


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


class Simulation:
    """The hybrid loop as a stepper: one loop, run to the stop time by simulate() and tick by tick by the real-time runner.

    Between calls it sits at time `t`: after events() with the events at t processed (sample
    hits, MAJOR updates, the logged row), after advance_to(t) just before them.

        sim = Simulation(system, settings)
        with sim.numerics():
            sim.events()            # the start: init, the hits at t0, the first row
            sim.advance_to(t1)      # integrate, processing every event before t1
            sim.events()            # the hits and the row at t1
        result = sim.result()

    The calls raise what the run raises: a GflowError (a block's function that raised is
    diagnosed into a BlockRuntimeError naming it), KeyboardInterrupt; what was logged so
    far stays in `times` and `rows`, and the simulation cannot be advanced any further.
    """

    def __init__(self, system: CompiledSystem, settings: SimSettings, *, batch: int | None = None,
                 progress=None):
        self.system = system
        self.progress = progress  # progress(t, stats) every PROGRESS_STEPS accepted steps, or None
        self.settings = settings.resolved()
        self.stats = RunStats(solver=self.settings.tableau.name)
        self.times: list[float] = []
        self.rows: list[tuple] = []
        self.tol = _time_tol(self.settings.stop - self.settings.start)
        self.t = self.settings.start
        self.x = None
        self._loop = self._run(batch)
        next(self._loop)  # set up, then wait for the first command

    @staticmethod
    def numerics():
        """The numpy error state to run in: overflow and 0/0 in block code are found by the
        NaN/Inf checks, which name the block."""
        return np.errstate(over="ignore", invalid="ignore", divide="ignore")

    def events(self) -> None:
        """Process the events at the current time (the first call: the start of the run)."""
        self._send(_EVENTS)

    def advance_to(self, t_end: float) -> None:
        """Integrate up to t_end (at most the stop time), processing every event before it."""
        self._send(min(float(t_end), self.settings.stop))

    def _send(self, command) -> None:
        try:
            self._loop.send(command)
        except StopIteration:
            raise RuntimeError("this simulation has ended (an earlier call failed)") from None

    def result(self, *, interrupted: bool = False, error: GflowError | None = None) -> Result:
        if not self.stats.switching and self.stats.chatter():  # the blocks its warning names, found when due
            self.stats.switching = switching_blocks(self.system.plan)
        return Result.from_rows(self.system.log_names, self.times, self.rows, stats=self.stats,
                                settings=self.settings, interrupted=interrupted, error=error,
                                name=self.system.plan.checked.diagram.name)

    def _run(self, batch: int | None):
        """The loop, as a generator: each command sent is EVENTS or a time to advance to."""
        system, s, stats = self.system, self.settings, self.stats
        tab = s.tableau.with_tolerances(s.rtol, s.atol)
        plan = system.plan
        t0, tf = s.start, s.stop
        tol = self.tol
        x = system.reset(batch)
        # a batch: the variants still running; one that goes NaN/Inf is marked failed and left out
        alive = None if batch is None else np.ones(batch, dtype=bool)
        rhs, signals = system.rhs, system.signals
        major_update = system.major_update if plan.major else None
        mode_update = system.mode_update  # None without modes
        # variable-step solvers end a step where a mode switches inside it (Simulink's zero-crossing location)
        mode_check = system.mode_check if tab.adaptive else None
        slope_in_K = tab.fsal or tab.P is not None  # f at a step's end: its last stage, or unused (own interpolant)
        mode_changed = False  # the modes changed at the start of the step ahead
        modes_checked = False  # mode_check found no switch at the end of the step just taken
        clock = _Clock(plan.rates, t0, tol)
        bps = collect_breakpoints(system, t0, tf)
        n_bps = len(bps)
        has_rates = bool(plan.rates)
        step_fn = stepper(tab)  # the method's generated step, looked up once
        # a single run of a fused system steps in floats, its error norm included (None: the arrays' step)
        float_step = system.float_step(tab, s.rtol, s.atol) if batch is None else None
        evals = tab.evals_per_step(x.shape[0])  # derivative evaluations a step adds
        bi = 0
        tiny = TINY_STEP * (tf - t0) if tab.adaptive else 0.0  # a step this short is counted (chatter)
        tiny_run = 0  # tiny steps in a row (a stuck run: STUCK_STEPS); -1: no block switches, never stuck
        progress = self.progress
        out_dt = s.output_step
        n_grid = int(math.floor((tf - t0) / out_dt * (1 + 1e-12) + 1e-9))
        grid_end_extra = (t0 + n_grid * out_dt) < tf - tol
        ko = 0  # index of the next logging time

        def out_time(k: int) -> float:
            return t0 + k * out_dt if k <= n_grid else tf

        n_out = n_grid + 1 + (1 if grid_end_extra else 0)
        times, rows = self.times, self.rows
        t = t0
        started = False
        K = None
        t_cap = math.inf
        k1 = None
        h = step = s.step
        j = 0  # fixed-step grid index
        command = yield
        try:
            while True:
                pending = command is _EVENTS  # events at t still to process
                t_end = t if pending else command
                while True:
                    if pending:
                        changed = not started
                        if not started:
                            system.init(t, x)
                        due = clock.due(t) if has_rates else None
                        if major_update and started and (t_cap < t or due):
                            # at a breakpoint or a sample hit, MAJOR state records the left limit, as the
                            # step's stages saw it, then (below) the value from t on: a delay's history
                            # keeps both sides of the jump
                            major_update(t_cap if t_cap < t else _before(t), x)
                        if due:
                            system.hit(due)(t, x)
                            stats.sample_hits += 1
                            changed = True
                        if major_update:
                            major_update(t, x)
                            changed = True
                        if mode_update is not None:
                            # unchanged where the step's end was checked and no hit or MAJOR update since
                            mode_changed = False if modes_checked and not due and not major_update \
                                else mode_update(t, x)
                            modes_checked = False
                            if mode_changed:
                                changed = True  # a switch held over the step ahead changed: a fresh k1
                        while started and bi < n_bps and bps[bi] <= t + tol:
                            bi += 1
                            changed = True
                        if ko < n_out and abs(out_time(ko) - t) <= tol:
                            row = signals(t, x)
                            if not _finite_row(row) and not _still_running(row, alive, t, stats):
                                raise _nonfinite(system, tab, t, x, 0.0, None, math.inf)
                            rows.append(row)
                            times.append(t)
                            ko += 1
                        if changed or not tab.fsal:
                            k1 = rhs(t, x)
                            stats.nfev += 1
                        elif K is not None:  # else no step since the last events: k1 is f(t, x) still
                            k1 = K[-1]
                        if not started:
                            h = _initial_step(rhs, t, x, k1, tab, s, stats) if tab.adaptive else s.step
                            started = True
                        pending = False
                    if not t < t_end - tol:
                        break
                    t_bp = bps[bi] if bi < n_bps else math.inf
                    t_event = clock.next_time() if has_rates else math.inf
                    if t_bp < t_event:
                        t_event = t_bp
                    if t_end < t_event:
                        t_event = t_end  # t_end <= tf
                    if tab.adaptive:
                        h_try = min(h, s.max_step)
                        clamped = t + h_try >= t_event - tol
                        if clamped:
                            h_try = t_event - t
                        elif t + 2 * h_try > t_event and t_event - t >= 2 * s.min_step:
                            h_try = 0.5 * (t_event - t)  # two even steps rather than one and a sliver
                    else:
                        t_grid = t0 + (j + 1) * step
                        if ko < n_out:
                            t_out = out_time(ko)
                            if t_out < t_event:
                                t_event = t_out
                        if t_grid <= t_event + tol:
                            h_try, on_grid = t_grid - t, True
                            clamped = abs(t_grid - t_event) <= tol
                        else:
                            h_try, on_grid, clamped = t_event - t, False, True
                    t_new = t_event if clamped else t + h_try
                    # a step ending on a breakpoint integrates the source's value before the jump
                    t_cap = _before(t_new) if clamped and abs(t_new - t_bp) <= tol else math.inf
                    if float_step is not None:
                        x_new, K, err = float_step(t, x, h_try, k1, t_cap)
                    else:
                        x_new, K = step_fn(rhs, t, x, h_try, k1, t_cap)
                        err = None
                    stats.nfev += evals
                    if tab.adaptive:
                        if err is None:
                            err = (error_norm(tab, K, h_try, x, x_new, s.rtol, s.atol) if alive is None
                                   else _worst_error(tab, K, h_try, x, x_new, s, alive))
                        if not err <= 1.0:  # also catches NaN
                            if h_try > s.min_step * (1 + 1e-9):
                                # NaN/Inf in a trial step: shrink as much as allowed and retry
                                stats.rejected += 1
                                stats.last_rejected_t = t
                                factor = step_factor(err, tab.err_order) if math.isfinite(err) else MIN_FACTOR
                                h = max(h_try * factor, s.min_step)
                                continue
                            if math.isfinite(err):
                                stats.forced_at_min_step += 1
                                if len(stats.forced_times) < MAX_MIN_STEP_TIMES:
                                    stats.forced_times.append(t_new)
                        factor = step_factor(err, tab.err_order) if math.isfinite(err) else 1.0
                        h = max(h, h_try * factor) if clamped else h_try * factor
                        h = min(max(h, s.min_step), s.max_step)
                    elif on_grid:
                        j += 1
                    # one add.reduce is cheap; NaN/Inf anywhere makes the sum non-finite (an overflow of
                    # the sum alone only sends us to the exact element-wise check)
                    if not math.isfinite(float(np.add.reduce(x_new, axis=None))) and not np.all(np.isfinite(x_new)) \
                            and not _still_running((x_new,), alive, t_new, stats):
                        raise _nonfinite(system, tab, t, x, h_try, K, t_cap)
                    f_new = None
                    t_full, x_full = t_new, x_new  # the step as taken (its dense output)
                    if mode_check is not None and not mode_check(t_new, x_new):
                        modes_checked = True
                    elif mode_check is not None:
                        # a mode switched inside the step: end the step just past the switch, on the
                        # dense output (unless the trajectory slides along the switching surface)
                        f_new = K[-1] if slope_in_K else rhs(min(t_full, t_cap), x_full)
                        t_sw = _locate_switch(mode_check, tab, t, x, t_new, x_new, K, f_new, tol)
                        if t_sw < t_new - tol and not (mode_changed and t_sw - t < SLIDING_SHARE * h_try):
                            t_new, x_new = t_sw, dense_output(tab, t, x, t_full, x_full, K, f_new, t_sw)
                            stats.switches_located += 1
                    # dense output inside the step (variable-step solvers)
                    if ko < n_out and out_time(ko) < t_new - tol:
                        if f_new is None:
                            f_new = K[-1] if slope_in_K else rhs(min(t_full, t_cap), x_full)
                        while ko < n_out and out_time(ko) < t_new - tol:
                            to = out_time(ko)
                            xi = dense_output(tab, t, x, t_full, x_full, K, f_new, to)
                            row = signals(to, xi)
                            if not _finite_row(row) and not _still_running(row, alive, to, stats):
                                raise _nonfinite(system, tab, t, x, h_try, K, t_cap, at=(to, xi))
                            rows.append(row)
                            times.append(to)
                            ko += 1
                    stats.steps += 1
                    if progress is not None and not stats.steps % PROGRESS_STEPS:
                        progress(t_new, stats)
                    h_done = t_new - t  # h_try, or less where a located switch ended the step
                    if h_done < tiny and h_done < COLLAPSED * stats.max_step_used:
                        stats.tiny_steps += 1
                        if stats.tiny_steps == CHATTER:
                            stats.chatter_t = t_new
                        if tiny_run >= 0:
                            tiny_run += 1
                            if tiny_run >= STUCK_STEPS:
                                stats.switching = stats.switching or switching_blocks(plan)
                                if stats.switching:
                                    raise _stuck(stats, t_new, h_done, tf - t0)
                                tiny_run = -1
                    elif tiny_run > 0:
                        tiny_run = 0
                    if h_done < stats.min_step_used:
                        stats.min_step_used = h_done
                    if h_done > stats.max_step_used:
                        stats.max_step_used = h_done
                    t, x = t_new, x_new
                    pending = t < t_end - tol  # the events at t_end wait for the next command
                self.t, self.x = t, x
                command = yield
        except GflowError:
            raise
        except Exception as e:  # a block's function raised: find which, and say where
            error = _diagnose_exception(system, t, x, e)
            if error is None:
                raise
            raise error from e


def simulate(system: CompiledSystem, settings: SimSettings, *, batch: int | None = None,
             progress=None) -> Result:
    """Run the compiled system from start to stop; a Ctrl-C ends it early with what was logged.

    progress(t, stats), if given, hears where the run is every PROGRESS_STEPS accepted steps.
    """
    wall0 = time.perf_counter()
    sim = Simulation(system, settings, batch=batch, progress=progress)
    interrupted = False
    error: GflowError | None = None
    try:
        with sim.numerics():
            sim.events()
            sim.advance_to(sim.settings.stop)
            sim.events()
    except KeyboardInterrupt:
        interrupted = True
    except GflowError as e:
        error = e
    finally:
        sim.stats.wall_s = time.perf_counter() - wall0
    return sim.result(interrupted=interrupted, error=error)


def evaluate_step_by_step(system: CompiledSystem, t: float, x):
    """Evaluate every block's outputs and derivatives one by one (slow, for diagnosis).

    Yields (block name, what, value, u, state) for each call, in evaluation order, with the
    held outputs of sampled blocks as the compiled code uses them; raises nothing itself:
    an exception is yielded as the value, and ends the walk.
    """
    plan = system.plan
    atoms = plan.checked.atoms
    held = getattr(getattr(system, "_gen", None), "held_index", {})
    vals: dict[tuple[int, int], object] = {}
    Z = system.Z
    for i in plan.order:
        info = atoms[i].info
        if plan.kind(i) == "discrete" and (i, 0) in held:
            for j in range(len(info.outputs)):
                vals[(i, j)] = system.H[held[(i, j)]]
            continue
        if i in plan.x_slices:
            a, b = plan.x_slices[i]
            st = x[a:b]
        elif i in plan.z_slices:
            a, b = plan.z_slices[i]
            st = Z[a:b]
        else:
            st = None
        u = tuple(vals.get(d, np.nan) for d in atoms[i].drivers) if info.feedthrough else None
        if not info.outputs:
            continue
        try:
            y = info.block.output(t, st, u, info.params)
        except Exception as e:  # noqa: BLE001 - reported to the user with the block
            yield info.name, "output", e, u, st
            return
        ys = y if len(info.outputs) > 1 else (y,)
        for j, v in enumerate(ys):
            vals[(i, j)] = v
        yield info.name, "output", y, u, st
    for i in sorted(plan.x_slices):
        info = atoms[i].info
        a, b = plan.x_slices[i]
        u = tuple(vals.get(d, np.nan) for d in atoms[i].drivers)
        try:
            modes = (system.M[slice(*plan.m_slices[i])],) if i in plan.m_slices else ()
            dx = info.block.derivative(t, x[a:b], u, info.params, *modes)
        except Exception as e:  # noqa: BLE001
            yield info.name, "derivative", e, u, x[a:b]
            return
        yield info.name, "derivative", dx, u, x[a:b]


def _stuck(stats: RunStats, t: float, h: float, span: float) -> SolverError:
    more = ", ..." if len(stats.switching) > 5 else ""
    return SolverError(
        f"the solver is stuck on a switch: {STUCK_STEPS:,} steps in a row shorter than {TINY_STEP:g} of the "
        f"run's span and {COLLAPSED:g} of its longest step (the last {h:.3g} s, the longest "
        f"{stats.max_step_used:.3g} s); the solution "
        f"slides along or sticks on a discontinuity of {', '.join(stats.switching[:5])}{more}, which every step "
        "across must be tiny to resolve. Fix: give the switch a smooth or a held form (coulomb_friction's "
        "threshold, the block behind a zero_order_hold), use a fixed-step solver, or set a min_step the run "
        f"may take (e.g. --min-step {max(span * 1e-5, 1e-9):.1g}: steps at min_step are accepted and counted)",
        t=t, code="E311")


def _locate_switch(check, tab, t0: float, x0, t1: float, x1, K, f1, tol: float) -> float:
    """A time just past a switch inside the step t0 -> t1: where check (a mode would change) turns
    true on the step's dense output (false at t0, true at t1), bisected to SWITCH_RESOLUTION of
    the step. Of several switches inside one step it finds one, usually the first."""
    lo, hi = t0, t1
    res = max(tol, SWITCH_RESOLUTION * (t1 - t0))
    while hi - lo > res:
        mid = 0.5 * (lo + hi)
        if check(mid, dense_output(tab, t0, x0, t1, x1, K, f1, mid)):
            hi = mid
        else:
            lo = mid
    return hi


def _before(t: float) -> float:
    return math.nextafter(t, -math.inf)


def _finite(v) -> bool:
    try:
        return bool(np.all(np.isfinite(v)))
    except TypeError:  # not numeric (a tuple of a multi-output block): check each
        return all(_finite(w) for w in v)


def _worst_error(tab, K, h: float, x, x_new, s: SimSettings, alive) -> float:
    """A batch's error norm: the worst running variant's, so one shared step sequence meets every variant's tolerance."""
    e = error_norm(tab, K, h, x, x_new, s.rtol, s.atol, axis=0)[alive]
    return float(e.max()) if e.size else 0.0


def _still_running(values, alive, t: float, stats: RunStats) -> bool:
    """A batch: mark the variants (last axis) with NaN/Inf among values failed at t; False when none is left.

    A failed variant's column runs on unchecked (the columns never mix) and is left out of
    the step-size control; the caller learns which failed from stats.failed_variants.
    Not a batch (alive is None): False, so the run stops with its error as before.
    """
    if alive is None:
        return False
    n = len(alive)
    bad = np.zeros(n, dtype=bool)
    for v in values:
        a = np.asarray(v, dtype=float)
        if a.ndim and a.shape[-1] == n:
            bad |= ~np.all(np.isfinite(a.reshape(-1, n)), axis=0)
        elif not np.all(np.isfinite(a)):
            bad[:] = True
    for k in np.flatnonzero(bad & alive):
        stats.failed_variants[int(k)] = t
    alive &= ~bad
    return bool(alive.any())


def _finite_row(row) -> bool:
    try:
        total = sum(row)  # one pass and one test for the common case
    except (TypeError, ValueError):  # signals of different shapes
        return all(_finite(v) for v in row)
    # a total can overflow although every value is finite: then look at each
    ok = math.isfinite(total) if isinstance(total, float) else bool(np.all(np.isfinite(total)))
    return ok or all(_finite(v) for v in row)


def _origin(system: CompiledSystem, t: float, x):
    """(block, what, t, values) of the first block whose value went bad from finite inputs and state."""
    for name, what, val, u, st in evaluate_step_by_step(system, t, x):
        if isinstance(val, BaseException):
            return name, f"{what} raised {type(val).__name__}: {val}", t, _shown(u, st)
        if not _finite(val) and (u is None or _finite(u)) and (st is None or _finite(st)):
            kind = "NaN" if np.any(np.isnan(np.asarray(val, dtype=float))) else "Inf"
            return name, f"{what} became {kind}", t, _shown(u, st)
    return None


def _shown(u, st) -> str:
    parts = []
    if u:
        parts.append(f"input u = {tuple(_plain(v) for v in u)}")
    if st is not None and np.size(st):
        parts.append(f"state x = {_plain(st)}")
    return ", ".join(parts)


def _nonfinite(system: CompiledSystem, tab, t: float, x, h: float, K, t_cap: float, at=None) -> SolverError:
    """The error for a NaN/Inf: the first block that produced it, looking at every stage of the step."""
    points = []
    if at is not None:
        points.append(at)
    if K is not None:  # the points the failing step evaluated f at, in order
        points.extend(tab.stage_points(t, x, h, K, t_cap))
    else:
        points.append((t, x))
    for tp, xp in points:
        if not _finite(xp):
            continue
        found = _origin(system, tp, xp)
        if found:
            name, what, when, values = found
            return SolverError(f"its {what}" + (f" ({values})" if values else "") + ": an input outside the "
                               "block's domain (a division by zero, the root of a negative number) or a diverging "
                               "solution; check the signals feeding it, or the step size",
                               t=when, block=name, code="E310")
    if K is None:
        x_new, t_bad = x, t
    else:
        x_new = points[-1][1] if tab.fsal else x + sum(h * w * K[j] for j, w in tab.weights)
        t_bad = t + h
    atoms = system.plan.checked.atoms
    bad = [atoms[i].info.name for i, (a, b) in sorted(system.plan.x_slices.items())
           if not _finite(np.asarray(x_new)[a:b])]
    return SolverError(f"the state of {', '.join(bad) or 'a block'} became NaN or Inf: the solution is diverging "
                       f"(an unstable loop, or a step too large for {tab.name}): try a smaller step or another "
                       "solver, or check the loop's stability", t=t_bad, block=bad[0] if bad else None, code="E310")


_PLAN_FILE = "<gflow plan: "
_CALL_RE = re.compile(r"\b(MU|[ODU])(\d+)\(|# K(\d+) (output|derivative|modes)$")


def _diagnose_exception(system: CompiledSystem, t: float, x, exc: Exception) -> GflowError | None:
    """A BlockRuntimeError naming the block whose function raised, with its t, u and x.

    The generated code's frame says which call raised and holds the values it passed; when
    the exception did not come from a block's function (a gflow bug), None.
    """
    tb = exc.__traceback__
    frame_tb = None
    while tb is not None:
        if tb.tb_frame.f_code.co_filename.startswith(_PLAN_FILE):
            frame_tb = tb
        tb = tb.tb_next
    if frame_tb is not None:
        key = frame_tb.tb_frame.f_code.co_filename[len(_PLAN_FILE):-1]
        lines = system.source.get(key, "").splitlines()
        line = lines[frame_tb.tb_lineno - 1] if 0 < frame_tb.tb_lineno <= len(lines) else ""
        m = _CALL_RE.search(line)
        if m and m.group(1):
            return _block_error(system, int(m.group(2)), {"O": "output", "D": "derivative", "U": "update", "MU": "modes"}[m.group(1)],
                                frame_tb.tb_frame.f_locals, exc)
        if m:  # a block's kernel, pasted into the generated code
            return _block_error(system, int(m.group(3)), m.group(4), frame_tb.tb_frame.f_locals, exc)
    for name, what, val, u, st in evaluate_step_by_step(system, t, x):
        if isinstance(val, BaseException):
            return BlockRuntimeError(f"{what} raised {type(val).__name__}: {val}", t=t, block=name,
                                     u=u, x=None if st is None else np.asarray(st).tolist(), cause=val)
    return None


def _block_error(system: CompiledSystem, i: int, what: str, local: dict, exc: Exception) -> BlockRuntimeError:
    plan = system.plan
    atom = plan.checked.atoms[i]
    t = float(local.get("t", math.nan))
    u = None
    if what != "output" or atom.info.feedthrough:
        names = [f"s{plan.signal_index[d]}" for d in atom.drivers]
        if all(n in local for n in names):
            u = tuple(_plain(local[n]) for n in names)
    st = None
    if i in plan.x_slices and "x" in local:
        a, b = plan.x_slices[i]
        st = np.asarray(local["x"])[a:b].tolist()
    elif i in plan.x_slices and f"q{plan.x_slices[i][0]}" in local:  # the state as the float code's locals
        a, b = plan.x_slices[i]
        st = [float(local[f"q{k}"]) for k in range(a, b)]
    elif i in plan.z_slices:
        a, b = plan.z_slices[i]
        st = np.asarray(system.Z)[a:b].tolist()
    return BlockRuntimeError(f"its {what} raised {type(exc).__name__}: {exc}", t=t, block=atom.info.name,
                             u=u, x=st, cause=exc)


def _plain(v):
    return float(v) if np.ndim(v) == 0 else np.asarray(v).tolist()
