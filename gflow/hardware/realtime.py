"""The real-time runner: the hybrid loop paced by the wall clock, every device read and written once a tick, overruns and jitter measured, outputs made safe on every way out.

A run ticks at the diagram's base sample time T (the hardware blocks' common sample time
under --target hardware; the fastest rate, or the logging step, for a --realtime
simulation). Tick k is due at D_k = D_0 + k T on a monotonic clock (computed from k, never
accumulated). Between ticks the loop integrates the continuous parts up to t_k with the
chosen solver, sleeps until 0.5 ms before D_k and spins the rest; then, at D_k:

1. each device's `before_hit` (gflow/hardware/io.py): next_tick writes and the reads, one
   frame where the board has gflow's 0xFC00;
2. the diagram's events at t_k (sample hits, the logged row);
3. each device's `after_hit`: the same_tick writes.

A tick whose previous work (exchanges, hit, integration) ended after its deadline is an
overrun. Policy `skip` (default) runs no I/O for the ticks whose deadline has passed (the
diagram still computes them, on held inputs, and logs them with t_actual = NaN) and resumes
at the next deadline; `stop` ends the run. The log is written and flushed as the run goes
(with --out FILE.csv), one row a tick: the nominal time t, the signals, t_actual (when the
tick's exchange began, on the run's clock) and lateness (t_actual - t); the file is created
with the first row, so a run without a tick leaves none (gflow/hardware/streamed_log.py).

Ctrl-C or SIGTERM is a request: no tick's I/O starts after it (one during the open lets the
open finish, then runs no tick); a second one stops at once. The first decides the exit.

On every way out (stop time, Ctrl-C or SIGTERM, a block that raises, a lost or silent
device, an overrun under `stop`) every output is set to its safe value (PWM 0, level 0)
before the ports close. Exit status: 0 done, 1 a failure (the message says what, where and when),
130 Ctrl-C, 143 SIGTERM (gflow/hardware/tickstats.py: what the clock did).
"""

from __future__ import annotations

import gc
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from gflow.errors import DiagnosticSink, GflowError, SimulationError
from gflow.hardware.streamed_log import LogWriteError, StreamedLog
from gflow.hardware.tickstats import TickStats
from gflow.results import Result
from gflow.samplegrid import SampleGrid

__all__ = ["RealtimeRun", "RealtimeResult", "TickStats", "OverrunError", "LogWriteError", "StopSignals", "StopNow",
           "prepare_run", "run",
           "tick_period"]

SPIN_S = 0.5e-3             # the last part of a wait is spun, not slept: a sleep wakes up to ~0.1 ms late
SWITCH_INTERVAL_S = 1e-4    # the interpreter's thread switch interval during a run (default 5 ms)
STATUS_TTY_S = 0.25         # live status line: how often on a terminal
STATUS_PIPE_S = 1.0         # ... and as plain lines when stderr is not a terminal
POLICIES = ("skip", "stop")
EXIT_OK, EXIT_FAILED, EXIT_INTERRUPTED, EXIT_TERMINATED = 0, 1, 130, 143


class OverrunError(SimulationError):
    """A tick could not start on time and the overrun policy is `stop`."""


@dataclass
class RealtimeResult:
    """A finished real-time run: the log, the clock's statistics, what ended it."""

    result: Result
    ticks: TickStats
    policy: str
    ended: str                      # done | interrupted | terminated | failed
    message: str
    exit_status: int
    devices: list = field(default_factory=list)         # summaries, one per device
    safety: list = field(default_factory=list)          # problems setting outputs to 0 (empty: all done)
    out: str | None = None
    links: dict = field(default_factory=dict)           # device name -> LinkStats of its session (LINX)
    driven: bool = False                                # whether any device was opened (and so maybe driven)
    logged: bool = False                                # whether `out` was written (a run without a tick writes none)

    def summary(self) -> str:
        parts = []
        if self.result.stats is not None:
            parts.append(self.result.stats.summary())
        parts.append(self.ticks.summary(self.policy))
        parts.extend(self.devices)
        return "\n".join(parts)


class StopNow(BaseException):
    """A second Ctrl-C or SIGTERM: the run stops where it is, ended as the first signal asked."""


class StopSignals:
    """Ctrl-C and SIGTERM as requests to stop before the next tick's I/O; a second one interrupts
    at once (except while the outputs are being set to 0). The first decides how the run ended:
    interrupted (130) or terminated (143), however many follow."""

    def __init__(self):
        self.request: str | None = None
        self.count = 0
        self.protect = False
        self._previous = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame):
        self.count += 1
        if self.request is None:
            self.request = "terminated" if signum == signal.SIGTERM else "interrupted"
        if self.count >= 2 and not self.protect:
            raise StopNow

    def __exit__(self, *exc):
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()


class _Status:
    """The live one-line status on stderr: elapsed, period, overruns."""

    def __init__(self, enabled: bool, stop: float, stream=None):
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = enabled and hasattr(self.stream, "isatty") and self.stream.isatty()
        self.every = STATUS_TTY_S if self.tty else STATUS_PIPE_S
        self.stop = stop
        self.next_at = time.perf_counter() + self.every
        self.shown = False

    def update(self, now: float, t: float, ticks: TickStats) -> None:
        if not self.enabled or now < self.next_at:
            return
        self.next_at = now + self.every
        recent = ticks.t_actual[-50:]
        period = (recent[-1] - recent[0]) / (len(recent) - 1) if len(recent) > 1 else float("nan")
        late = max(ticks.t_actual[-1] - ticks.t_nominal[-1], 0.0) if ticks.t_actual else 0.0
        line = (f"t {t:8.3f} / {self.stop:g} s   period {period * 1e3:7.3f} ms   late {late * 1e3:6.3f} ms   "
                f"overruns {ticks.overruns}   skipped {ticks.skipped}")
        self.stream.write(("\r" + line) if self.tty else line + "\n")
        self.stream.flush()
        self.shown = True

    def close(self) -> None:
        if self.shown and self.tty:
            self.stream.write("\n")
            self.stream.flush()


def _wait_until(deadline: float) -> None:
    """Sleep until SPIN_S before the deadline, then spin on the monotonic clock."""
    perf = time.perf_counter
    remaining = deadline - perf() - SPIN_S
    if remaining > 0:
        time.sleep(remaining)
    while perf() < deadline:
        pass


def tick_period(checked, plan, settings) -> float:
    """The tick: the fastest hardware sample time under target hardware, else the fastest rate
    (or the logging step of a diagram without one)."""
    hw = [a.info.timing[0] for a in checked.atoms
          if a.info.block.hardware and a.info.block.hardware_io(a.info.params) is not None]
    if checked.target == "hardware" and hw:
        return min(hw)
    if plan.rates:
        return min(T for T, _ in plan.rates)
    return settings.resolved().output_step


class RealtimeRun:
    """One paced run of a compiled system with its devices (already bound, not yet opened)."""

    def __init__(self, system, settings, period_s: float, devices=(), *, policy: str = "skip",
                 out: str | None = None, status: bool = False, speed: float = 1.0):
        from gflow.settings import replace_settings
        if policy not in POLICIES:
            raise ValueError(f"overrun policy must be one of {', '.join(POLICIES)}, got {policy!r}")
        if not speed > 0:
            raise ValueError(f"the speed (simulated seconds per wall-clock second) must be > 0, got {speed!r}")
        if speed != 1.0 and any(d.paced_by_hardware for d in devices):
            raise ValueError("a run with hardware in it goes at real time (speed 1): the board's clock is the wall's")
        self.system = system
        self.T = float(period_s)
        self.speed = float(speed)
        self.wall_T = self.T / self.speed   # a tick's wall-clock period: 0 when as fast as it goes (speed inf)
        s = settings
        self.start = s.start
        self.grid = SampleGrid(self.T)   # tick k at start + k T: the grid of the time since the start
        self.N = self.grid.count(0.0, s.stop - s.start) - 1
        if self.N < 1:
            raise ValueError(f"the run from {s.start:g} s to {s.stop:g} s is shorter than one tick ({self.T:g} s)")
        self.settings = replace_settings(s, stop=self.start + self.N * self.T, output_step=self.T)
        self.devices = list(devices)
        self.policy = policy
        self.out = out
        self.status_enabled = status
        self.ticks = TickStats(self.T, planned=self.N + 1)
        self.t_actual: list[float] = []      # one per logged row
        self._written = 0

    def _units(self) -> dict:
        return dict(getattr(self.system.plan.checked, "units", {}) or {})

    def _t(self, k: int) -> float:
        return self.start + self.grid.time(k)

    def _take_rows(self, tick_time: float | None, actual: float) -> None:
        """Give every row logged since the last call its actual time (NaN: a tick without I/O)."""
        sim, grid = self.sim, self.grid
        k = None if tick_time is None else grid.index(tick_time - self.start)
        for n in range(self._written, len(sim.times)):
            t = sim.times[n]
            since = t - self.start
            ta = actual if k is not None and grid.is_hit(since) and grid.index(since) == k else math.nan
            self.t_actual.append(ta)
            if self.log is not None:
                self.log.write(t, sim.rows[n], ta)
        self._written = len(sim.times)
        if self.log is not None:
            self.log.flush()

    def run(self) -> RealtimeResult:
        from gflow.simulate import Simulation

        ended, message, error = "done", "stop time reached", None
        self.log = None
        self.k = 0
        self.wall_s = 0.0
        loop_start = time.perf_counter()
        signals = StopSignals()
        status = _Status(self.status_enabled, self.settings.stop)
        gc_was = gc.isenabled()
        switch_was = sys.getswitchinterval()
        self.sim = sim = Simulation(self.system, self.settings)
        if self.out:
            try:
                self.log = StreamedLog(self.out, list(self.system.log_names), self._units())
            except OSError as e:
                from gflow.errors import UsageError
                raise UsageError(f"cannot write '{self.out}': {e.strerror or e}") from None
        self.opened = []
        self.phase = "opening"
        try:
            with signals, sim.numerics():
                for d in self.devices:
                    if signals.request:
                        break           # asked to stop: open no more, run no tick
                    d.open()
                    self.opened.append(d)
                if not signals.request:
                    self.phase = "running"
                    gc.collect()
                    gc.disable()   # a collection in the loop is a pause of milliseconds
                    # another Python thread (a device's writer, a board simulated in this process)
                    # holds the interpreter for up to the switch interval (5 ms) when the loop wants it
                    sys.setswitchinterval(SWITCH_INTERVAL_S)
                    self._loop(sim, signals, status)
        except (StopNow, KeyboardInterrupt):
            signals.request = signals.request or "interrupted"
        except GflowError as e:
            ended, error = "failed", e
            if self.phase == "opening":
                message = f"{e} (while opening the devices, before the first tick)"
            else:
                when = f"tick {self.k} of {self.N}, t = {self._t(self.k):.6g} s"
                message = str(e) if isinstance(e, SimulationError) and e.t is not None else f"{e} (at {when})"
        finally:
            self.wall_s = time.perf_counter() - loop_start
            if gc_was:
                gc.enable()
            sys.setswitchinterval(switch_was)
            status.close()
            late_error = None
            try:  # rows a tick logged before it failed, without its exchange's time: NaN, and into the CSV
                self._take_rows(None, math.nan)
            except LogWriteError as e:
                late_error = e
            safety = self._leave_safe(signals)
            self.log_error = self.log_error or late_error
        sim.stats.wall_s = self.wall_s
        if signals.request and ended == "done":
            ended = signals.request
            where = ("while opening the devices, before the first tick" if self.phase == "opening"
                     else f"at t = {sim.times[-1]:.6g} s" if sim.times else "before the first tick")
            message = f"{ended} {where}"
        if ended == "done" and self.log_error is not None:
            ended, message = "failed", str(self.log_error)
        interrupted = ended in ("interrupted", "terminated")
        return self._finish(sim.result(interrupted=interrupted, error=error), ended, message, safety,
                            bool(self.opened))

    def _leave_safe(self, signals: StopSignals) -> list[str]:
        """Every opened device's outputs to their safe values, every device closed, the log closed;
        the problems setting outputs safe. A signal now is noted, never allowed to cut this short."""
        safety: list[str] = []
        signals.protect = True
        with signals:
            for d in self.devices:
                if d in self.opened or getattr(d, "client", None) is not None:
                    problem = d.safe_stop()
                    if problem:
                        safety.append(problem)
            for d in self.devices:
                d.close()
        self.log_error = self.log.close() if self.log is not None else None
        return safety

    def _finish(self, result: Result, ended: str, message: str, safety: list, driven: bool) -> RealtimeResult:
        """The RealtimeResult: the log with each row's actual time, the exit status, the devices' summaries."""
        n = len(result.t)
        ta = np.asarray(self.t_actual[:n], dtype=float)
        result.extra = {"t_actual": ta, "lateness": ta - result.t}
        result.units = {k: u for k, u in {**self._units(), "t_actual": "s", "lateness": "s"}.items()
                        if k in result.data or k in result.extra}
        status_code = {"done": EXIT_OK, "interrupted": EXIT_INTERRUPTED, "terminated": EXIT_TERMINATED,
                       "failed": EXIT_FAILED}[ended]
        if safety and status_code == EXIT_OK:
            status_code = EXIT_FAILED  # a run that could not leave its outputs safe did not succeed
        links = {d.name: d.link_stats for d in self.devices if getattr(d, "link_stats", None) is not None}
        return RealtimeResult(result, self.ticks, self.policy, ended, message, status_code,
                              [d.summary() for d in self.devices], safety, self.out, links, driven=driven,
                              logged=self.log is not None and self.log.rows > 0)

    def _loop(self, sim, signals: StopSignals, status: _Status) -> None:
        perf = time.perf_counter
        T, N = self.T, self.N
        ticks = self.ticks
        devices = self.devices
        Z = self.system.Z
        wall0 = perf()
        ready = wall0
        status.next_at = wall0 + status.every
        k = 0
        W = self.wall_T             # the wall-clock period of a tick (T at real time)
        while True:
            if signals.request:     # asked to stop: no I/O of another tick
                return
            self.k = k
            t_k = self._t(k)
            deadline = wall0 + k * W
            if k > 0 and W > 0 and ready > deadline:  # the previous tick's work ended after this deadline
                ticks.overruns += 1
                if self.policy == "stop":
                    raise OverrunError(f"overrun: the loop was {(ready - deadline) * 1e3:.3f} ms late for this tick "
                                       f"(period {T * 1e3:g} ms, the last tick took {ticks.busy_s[-1] * 1e3:.3f} ms); "
                                       "use a longer sample_time, a faster link (baud, next_tick actuation with "
                                       "gflow's firmware) or --overrun skip", t=t_k, code="E450")
                m = min(int((ready - wall0) // W) + 1, N + 1)  # the first tick still ahead
                ticks.skipped += m - k
                sim.events()            # tick k, without I/O
                if m > N:
                    if k < N:
                        sim.advance_to(self._t(N))
                        sim.events()
                    self._take_rows(None, math.nan)
                    return
                sim.advance_to(self._t(m))
                self._take_rows(None, math.nan)
                k = m
                ready = perf()
                continue
            _wait_until(deadline)
            if signals.request:     # came while waiting for this tick: it sends nothing
                return
            began = perf()
            if k > 0 and W > 0 and began >= deadline + W:   # woken a whole period late (the machine was busy): missed too
                ready = began
                continue
            # the tick's time on the wall clock, in simulated seconds (as fast as it goes: none but its own)
            actual = t_k if W == 0 else self.start + (began - wall0) * self.speed
            for d in devices:
                d.before_hit(Z, t_k)
            t_read = perf()
            sim.events()
            t_hit = perf()
            for d in devices:
                d.after_hit(Z, t_k)
            ticks.t_nominal.append(t_k)
            ticks.t_actual.append(actual)
            ticks.io_s.append((t_read - began) + (perf() - t_hit))
            self._take_rows(t_k, actual)
            if signals.request or k == N:
                ticks.busy_s.append(perf() - began)
                return
            sim.advance_to(self._t(k + 1))
            ready = perf()
            ticks.busy_s.append(ready - began)
            status.update(ready, t_k, ticks)
            k += 1


def prepare_run(path: str, *, target: str = "hardware", devices: dict | None = None, settings: dict | None = None,
                set: dict | None = None, sink: DiagnosticSink | None = None, baud: int | None = None):
    """Load, check (hardware checks included), bind and compile; returns (checked, plan, system, binding,
    sink), the sink holding the warnings. DiagramError lists the mistakes (nothing is opened then).
    baud overrides the LINX devices' baud (UsageError when the board cannot take it)."""
    from gflow import api
    from gflow.compile import compile_plan
    from gflow.hardware.binding import Binding, bind
    from gflow.hardware_check import check_hardware

    if baud is not None:
        from gflow.hardware.device_config import check_baud_override
        check_baud_override(baud)
    sink = sink or DiagnosticSink()
    diagram, checked, plan = api.check(path, target=target, settings=settings, set=set, sink=sink)
    if target == "hardware":
        check_hardware(checked, sink, device_overrides=devices or {}, diagram=diagram)
    if checked is not None and target == "hardware":
        T = tick_period(checked, plan, checked.settings)
        start = checked.settings.start
        if not SampleGrid(T).is_hit(abs(start)):
            from gflow.errors import Pos
            sink.error(diagram.section_pos.get("simulation", Pos(path)), "E445",
                       f"the run starts at {start:g} s, not on a tick of {T:g} s",
                       why="the hardware blocks' sample hits are the ticks, at multiples of their sample_time",
                       fix="start at a multiple of the hardware sample_time (e.g. 0)")
    sink.raise_if_errors()
    binding = bind(checked, plan, devices or {}, baud) if target == "hardware" else Binding()
    return checked, plan, compile_plan(plan), binding, sink


def run(path: str, *, target: str = "hardware", devices: dict | None = None, settings: dict | None = None,
        set: dict | None = None, overrun: str = "skip", out: str | None = None, status: bool = False,
        baud: int | None = None) -> RealtimeResult:
    """Run a diagram in real time: against its devices (target hardware) or as a paced simulation.

    devices maps a device name to a port URL (--device); settings as the `simulation:` section;
    baud overrides the LINX devices' baud (--baud).
    Raises DiagramError for mistakes in the diagram (nothing is opened then); a failure while
    running ends in a RealtimeResult whose ended is 'failed', with the outputs set to 0.
    """
    checked, plan, system, binding, _ = prepare_run(path, target=target, devices=devices, settings=settings, set=set,
                                                    baud=baud)
    T = tick_period(checked, plan, checked.settings)
    runner = RealtimeRun(system, checked.settings, T, binding.devices, policy=overrun, out=out, status=status)
    return runner.run()
