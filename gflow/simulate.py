"""The hybrid loop: continuous integration between sample hits, discrete updates at the hits.

Each pass of the loop: the next event (the event clock: sample hits t_k = offset + k*T from
k, the sources' breakpoints, for fixed-step solvers the logging grid) -> the step size (the
solver's controller) -> the step -> accept or reject -> locate a mode switch inside it ->
log (variable-step solvers through the method's dense output) -> the events at its end.
Discrete outputs are held between hits. A NaN/Inf or a block that raises ends the run with
an error naming the block and the time; Ctrl-C ends it early; either way the Result keeps
what was logged.

The C backend (gflow.native, backend "auto" or "c") takes the whole steps between two events
into C, operation for operation as here (the same steps, the same values); the events, a mode
switch located inside a step and the diagnosis of a NaN stay in this loop.
"""

from __future__ import annotations

import math
import time

import numpy as np

from .compile import CompiledSystem
from .diagnose import diagnose_exception, evaluate_step_by_step, finite_row, nonfinite_error, still_running
from .errors import GflowError
from .events import EventClock, LogGrid, collect_breakpoints, time_tol
from .modelocate import ModeLocator, switching_blocks
from .results import Result
from .runstats import RunStats
from .settings import SimSettings, log_grid_warning
from .solvers import FORCED, REJECT, DenseStep, FixedStep, StepController, stepper

__all__ = ["Simulation", "simulate", "RunStats", "PROGRESS_STEPS", "switching_blocks", "collect_breakpoints",
           "evaluate_step_by_step"]

PROGRESS_STEPS = 2048  # accepted steps between two progress(t, stats) calls

_EVENTS = object()  # Simulation command: process the events at the current time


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
                 progress=None, backend: str | None = None):
        self.system = system
        self.progress = progress  # progress(t, stats) every PROGRESS_STEPS accepted steps, or None
        self.settings = settings.resolved()
        self.stats = RunStats(solver=self.settings.tableau.name)
        warning = log_grid_warning(settings, self.settings)
        if warning:
            self.stats.warnings.append(warning)
        self.times: list[float] = []
        self.rows: list[tuple] = []
        self.tol = time_tol(self.settings.stop - self.settings.start)
        self.t = self.settings.start
        self.x = None
        self._setup(batch)
        self._native = self._backend(backend, batch)
        self._loop = self._run()
        next(self._loop)  # wait for the first command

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
        """What the run logged, with its stats and settings (and how it ended, when not at the stop time)."""
        self.stats.name_switching(self._switching)
        n = min(len(self.times), len(self.rows))
        if hasattr(self.rows, "array"):  # the C loop's log (gflow.native.column): scalar signals, as arrays
            names = self.system.log_names
            table = self.rows.array(n, len(names))
            data = {name: table[:, k].copy() for k, name in enumerate(names)}
            return Result(self.times.array(n), data, stats=self.stats, settings=self.settings,
                          interrupted=interrupted, error=error, name=self.system.plan.checked.diagram.name)
        return Result.from_rows(self.system.log_names, self.times, self.rows, stats=self.stats,
                                settings=self.settings, interrupted=interrupted, error=error,
                                name=self.system.plan.checked.diagram.name)

    def _setup(self, batch: int | None) -> None:
        """The run's parts: the state, the method and its step, its controller, the event clock, the modes."""
        system, s = self.system, self.settings
        tab = self._tab = s.tableau.with_tolerances(s.rtol, s.atol)
        t0, tf, tol = s.start, s.stop, self.tol
        self.x = system.reset(batch)
        self.stats.watch_loops(system.namespace.get("LOOPS"))  # algebraic loops: counts from zero, no warm start
        # a batch: the variants still running; one that goes NaN/Inf is marked failed and left out
        self._alive = None if batch is None else np.ones(batch, dtype=bool)
        self._rhs = system.rhs
        self._major = system.major_update if system.plan.major else None
        self._modes = ModeLocator(system, adaptive=tab.adaptive, tol=tol)
        self._log = LogGrid(t0, tf, s.output_step, tol)
        self._clock = EventClock(system.plan.rates, collect_breakpoints(system, t0, tf), self._log, t0, tol,
                                 log_ends_steps=not tab.adaptive)
        self._control = (StepController(tab, s.rtol, s.atol, s.min_step, s.max_step, tol, self._alive)
                         if tab.adaptive else FixedStep(t0, s.step, tol))
        self._step = self._step_function(tab, batch)
        self._evals = tab.evals_per_step(self.x.shape[0])  # derivative evaluations a step adds
        self._dense = DenseStep(tab, self._rhs)
        self._started = False
        self._k1 = None
        self.stats.watch_steps(tf - t0, tab.adaptive)

    def _backend(self, backend: str | None, batch: int | None):
        """The C loop (gflow.native) where the run can take it and backend allows (auto, c), else None
        (Python); the summary says which ran, and why not C."""
        from .native.segment import choose
        choice = choose(self.system, self.settings, backend, batch)
        self.stats.backend = "c" if choice.native else "python"
        self.stats.warnings.append(choice.line)
        return choice.make(self) if choice.native else None

    def _step_function(self, tab, batch: int | None):
        """step(t, x, h, k1, t_cap) -> (x_new, stages, error norm or None): a single run of a fused
        system steps in floats, its error norm included; otherwise the method's generated step."""
        s = self.settings
        float_step = self.system.float_step(tab, s.rtol, s.atol) if batch is None else None
        if float_step is not None:
            return float_step
        step_fn, rhs, control = stepper(tab), self._rhs, self._control

        def step(t, x, h, k1, t_cap):
            x_new, K = step_fn(rhs, t, x, h, k1, t_cap)
            return x_new, K, control.error(K, h, x, x_new) if tab.adaptive else None
        return step

    def _run(self):
        """The loop, as a generator: each command sent is EVENTS or a time to advance to."""
        stats, clock, control, log = self.stats, self._clock, self._control, self._log
        tol, evals, step, dense, progress = self.tol, self._evals, self._step, self._dense, self.progress
        locate = self._modes.switch_in if self._modes.check is not None else None
        switching, native = self._switching, self._native
        t, x = self.t, self.x
        K, k1, t_cap = None, None, math.inf
        command = yield
        try:
            while True:
                pending = command is _EVENTS  # events at t still to process
                t_end = t if pending else command
                while True:
                    if pending:
                        k1 = self._events_at(t, x, t_cap, K)
                        pending = False
                    if not t < t_end - tol:
                        break
                    if native is not None and native.current:  # whole steps in C, up to the next event
                        kind, t, x, k1, K, t_cap, trial = native.run(t, x, k1, t_end)
                        if kind == "events" or kind == "start":
                            pending = kind == "events" and t < t_end - tol
                            continue
                        h_try, t_new, x_new, K, t_cap = trial  # accepted in C: the rest is the loop's below
                        if kind == "stuck":
                            stats.switching = switching()
                            raise stats.stuck(t_new, t_new - t)
                    else:
                        t_event = clock.next_event(t_end)               # the next event
                        h_try, clamped = control.propose(t, t_event)    # the step size
                        t_new = t_event if clamped else t + h_try
                        t_cap = clock.cap(t_new) if clamped else math.inf
                        x_new, K, err = step(t, x, h_try, k1, t_cap)    # the step
                        stats.record_evaluations(evals)
                        verdict = control.judge(err, h_try, clamped)    # accept or reject
                        if verdict == REJECT:
                            stats.record_rejection(t)
                            continue
                        if verdict == FORCED:
                            stats.record_forced(t_new)
                    # one add.reduce is cheap; NaN/Inf anywhere makes the sum non-finite (an overflow of
                    # the sum alone only sends us to the exact element-wise check)
                    if not math.isfinite(float(np.add.reduce(x_new, axis=None))):
                        self._check_state(t, x, h_try, K, t_cap, t_new, x_new)
                    taken = None
                    if locate is not None:  # a mode switched inside the step: end it just past the switch
                        taken = dense.of(t, x, h_try, t_new, x_new, K, t_cap)
                        t_sw = locate(taken, h_try)
                        if t_sw is not None:
                            t_new, x_new = t_sw, taken.at(t_sw)
                            stats.record_switch()
                    if log.next_t < t_new - tol:  # logging instants inside the step (variable step)
                        self._log_inside(taken or dense.of(t, x, h_try, t_new, x_new, K, t_cap), t_new)
                    stats.record_step(t_new, t_new - t, switching)
                    if progress is not None and not stats.steps % PROGRESS_STEPS:
                        progress(t_new, stats)
                    t, x = t_new, x_new
                    pending = t < t_end - tol  # the events at t_end wait for the next command
                self.t, self.x = t, x
                command = yield
        except GflowError:
            raise
        except Exception as e:  # a block's function raised: find which, and say where
            error = diagnose_exception(self.system, t, x, e)
            if error is None:
                raise
            raise error from e

    def _events_at(self, t: float, x, t_cap: float, K):
        """Process the events at t (the start of the run, sample hits, MAJOR updates, the modes,
        breakpoints, the logged row); returns k1 = f(t, x) for the step ahead (FSAL: the last
        step's last stage when nothing changed). t_cap and K: the last step's."""
        system, stats, major = self.system, self.stats, self._major
        started = self._started
        changed = not started
        if not started:
            system.init(t, x)
        due = self._clock.due(t)
        if major is not None and started and (t_cap < t or due):
            # at a breakpoint or a sample hit, MAJOR state records the left limit, as the step's
            # stages saw it, then (below) the value from t on: a delay's history keeps both sides of the jump
            major(t_cap if t_cap < t else math.nextafter(t, -math.inf), x)
        if due:
            system.hit(due)(t, x)
            stats.record_hit()
            changed = True
        if major is not None:
            major(t, x)
            changed = True
        # a mode held over the step ahead that changed: a fresh k1
        if self._modes.update is not None and self._modes.at_events(t, x, bool(due) or major is not None):
            changed = True
        if started and self._clock.pass_breakpoints(t):
            changed = True
        if abs(self._log.next_t - t) <= self.tol:
            self._log_row(t, x)
        k1 = self._k1
        if changed or not self._tab.fsal:
            k1 = self._rhs(t, x)
            stats.record_evaluations(1)
        elif K is not None:  # else no step since the last events: k1 is f(t, x) still
            k1 = K[-1]
        if not started:
            stats.record_evaluations(self._control.start(self._rhs, t, x, k1, self.settings.step))
            self._started = True
        self._k1 = k1
        return k1

    def _log_row(self, t: float, x) -> None:
        row = self.system.signals(t, x)
        if not finite_row(row) and not still_running(row, self._alive, t, self.stats):
            raise nonfinite_error(self.system, self._tab, t, x, 0.0, None, math.inf)
        self.rows.append(row)
        self.times.append(t)
        self._log.advance()

    def _log_inside(self, taken: DenseStep, t_new: float) -> None:
        """Log the instants before t_new inside the step just taken, on its dense output."""
        log, tol, signals = self._log, self.tol, self.system.signals
        while log.next_t < t_new - tol:
            to = log.next_t
            xi = taken.at(to)
            row = signals(to, xi)
            if not finite_row(row) and not still_running(row, self._alive, to, self.stats):
                raise nonfinite_error(self.system, self._tab, taken.t0, taken.x0, taken.h, taken.K, taken.t_cap,
                                      at=(to, xi))
            self.rows.append(row)
            self.times.append(to)
            log.advance()

    def _check_state(self, t: float, x, h: float, K, t_cap: float, t_new: float, x_new) -> None:
        """The step's state is not all finite: a batch marks its failed variants and goes on while some
        are left; otherwise the error naming the block where it began."""
        if not np.all(np.isfinite(x_new)) and not still_running((x_new,), self._alive, t_new, self.stats):
            raise nonfinite_error(self.system, self._tab, t, x, h, K, t_cap)

    def _switching(self) -> list[str]:
        return switching_blocks(self.system.plan)


def simulate(system: CompiledSystem, settings: SimSettings, *, batch: int | None = None,
             progress=None, backend: str | None = None) -> Result:
    """Run the compiled system from start to stop; a Ctrl-C ends it early with what was logged.

    progress(t, stats), if given, hears where the run is every PROGRESS_STEPS accepted steps.
    backend: "auto" (C where the run can take it), "c" (UsageError where it cannot) or "python";
    None: $GFLOW_BACKEND, else auto (gflow.native.segment).
    """
    wall0 = time.perf_counter()
    sim = Simulation(system, settings, batch=batch, progress=progress, backend=backend)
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


