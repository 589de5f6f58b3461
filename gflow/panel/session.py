"""A panel session: one diagram run again and again in real time, its knobs set while it runs, its log and status read by the page.

    s = Session("diagrams/maglev_pid.yaml")          # checks the diagram and its panel
    s.start()                                        # a run in its own thread, paced by the wall clock
    s.set_knob("pid.kp", 8.0)                        # compiled now, applied at the next tick
    times, rows = s.rows_since(0)
    s.stop()                                         # every output to 0 on the rig
    s.write_csv("run.csv")

A run is the real-time runner of `gflow run --realtime` / `--target hardware` with one more
"device" first in its list, the panel's hook: at each tick, before any I/O, it applies the
knob changes compiled since the last tick and ends the run when stop was pressed (as a
Ctrl-C does, so the runner sets every output to 0 before the ports close).

With `panel: repeat: T` a run stops at t = T and starts again from t = 0 (a triggered scope,
LabVIEW's "run continuously"): the same compiled system with the knobs' code swapped in, its
states reset; each repeat is a run of its own (run_id), so the scopes and the CSV show the
latest response whole. A rig (--target hardware) is not repeated: it runs on.
"""

from __future__ import annotations

import collections
import math
import threading
import time
from dataclasses import replace

import numpy as np

from ..errors import DiagnosticSink
from .knobs import KnobError, Retuner
from .rt import RealtimeRun, RunHook, prepare_run, tick_period

PANEL_STOP_S = 600.0      # a panel run ends by itself after this much simulated time (--stop to change)
REDRAW_AFTER_S = 0.25     # the drawing follows the knobs once they have been still this long
JOIN_TIMEOUT_S = 10.0
RECENT_TICKS = 1000       # the status's lateness and period: over the last this many ticks
_DRAW_LOCK = threading.Lock()  # matplotlib draws one figure at a time


class PanelStop(KeyboardInterrupt):
    """Raised by the panel's hook at a tick to end the run as a Ctrl-C does (outputs to 0, log kept)."""


class _PanelHook(RunHook):
    """The panel's place in the runner's device list: applies knob changes, ends the run on request."""

    name = "panel"
    client = None
    link_stats = None

    def __init__(self, session: "Session", retuner: Retuner):
        self.session = session
        self.retuner = retuner
        self.pending: collections.deque = collections.deque()
        self.stop_requested = False
        self.applied = 0

    def _end(self, t: float) -> None:
        if self.stop_requested:
            raise PanelStop(f"stopped from the panel at t = {t:.6g} s")

    def open(self) -> None:
        # a loop that overruns tick after tick runs no device's before_hit until it catches up, but it
        # processes each tick's events: there a stop request is seen too, while every row logged has
        # its actual time (the runner opens the devices after making the simulation)
        runner = self.session.runner
        sim = getattr(runner, "sim", None)
        if sim is not None:
            events = sim.events

            def events_or_stop() -> None:
                if len(runner.t_actual) >= len(sim.times):
                    self._end(sim.t)
                events()
            sim.events = events_or_stop

    def before_hit(self, Z, t: float) -> None:
        self._end(t)
        while self.pending:
            swap = self.pending.popleft()
            self.retuner.apply(swap)
            self.applied += 1
            self.session._applied(t, swap)

    def describe(self) -> str:
        return "the panel"

    def summary(self) -> str:
        return f"panel: {self.applied} knob change{'s' if self.applied != 1 else ''} applied"


class Session:
    """One diagram on the panel: checked once, then run, stopped and restarted from the page."""

    def __init__(self, path: str, *, target: str = "simulation", devices: dict | None = None,
                 settings: dict | None = None, sets: dict | None = None, stop: float | None = None,
                 speed: float = 1.0):
        from .spec import check_panel
        self.path = path
        self.target = target
        self.speed = float(speed)   # simulated seconds per wall-clock second (inf: as fast as it goes)
        self.devices = dict(devices or {})
        self.settings = {k: v for k, v in (settings or {}).items() if v is not None}
        self.settings["stop"] = float(stop) if stop is not None else self.settings.get("stop", PANEL_STOP_S)
        self.sets = dict(sets or {})
        sink = DiagnosticSink()
        # everything a run needs is checked now, so a mistake is reported before the server starts
        checked, plan, _, _, sink = prepare_run(path, target=target, devices=self.devices,
                                                settings=self.settings, set=self.sets, sink=sink)
        self.warnings = list(sink.items)
        diagram = self.diagram = checked.diagram
        self.checked = checked
        self.period_s = tick_period(checked, plan, checked.settings)
        psink = DiagnosticSink()
        self.panel = check_panel(diagram, checked, psink)
        psink.raise_if_errors()
        # a repeat restarts a simulation; a rig runs on (its devices are not opened anew every period)
        self.repeat = self.panel.repeat if target == "simulation" else None
        self.knobs = {k.key: k for k in self.panel.knobs}
        self.values = {k.key: k.initial for k in self.panel.knobs}
        self.svg_version = 0         # counts the drawings: a page shows the newest
        self._redraw_timer: threading.Timer | None = None
        self.svg, self.probes = self._drawing()
        # the log: the diagram's, and every signal a wire of the top level carries (the probes)
        self.log_names = list(checked.log) + [p.signal for p in self.probes if p.signal not in checked.log]
        self.units = dict(checked.units)
        self.changes: list[tuple[float, str, float]] = []   # (t, key, value) applied, this run
        self.last_compile_s = math.nan
        self.last_apply_s = math.nan
        self.run_id = 0
        self.state = "idle"          # idle | running | stopped | done | failed
        self.message = "press start"
        self.runner = None
        self.hook = None
        self.repeats = 0             # how many times the current run started again (panel: repeat)
        self.last_repeat = None      # the RealtimeResult of the last repeat run whole
        self.result = None           # the last finished run's RealtimeResult
        self._thread: threading.Thread | None = None
        self._lock = threading.RLock()
        self._wall0 = 0.0

    # --- running -------------------------------------------------------------------------------
    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> str | None:
        """Start a run from t = 0 with the knobs' values; returns a problem's text, or None."""
        from ..compile import compile_plan
        from ..errors import GflowError
        with self._lock:
            if self.running:
                return None
            sets = {**self.sets, **self.values}
            try:
                checked, plan, system, binding, _ = prepare_run(self.path, target=self.target, devices=self.devices,
                                                               settings=self.settings, set=sets)
                if self.log_names != list(checked.log):
                    checked = replace(checked, log=list(self.log_names))
                    plan = replace(plan, checked=checked)
                    system = compile_plan(plan)
                retuner = Retuner(system, checked)
                self.hook = _PanelHook(self, retuner)
                settings = checked.settings
                if self.repeat is not None:   # a run a repeat long, started again when it is done
                    settings = replace(settings, stop=min(settings.stop, settings.start + self.repeat))
                self._run_args = (system, settings, tick_period(checked, plan, checked.settings),
                                  list(binding.devices))
                self.runner = self._runner()
            except (GflowError, ValueError) as e:
                self.state, self.message = "failed", str(e)
                return str(e)
            self.devices_bound = list(binding.devices)
            self._begin(checked.settings.start)
            self.repeats = 0
            self.state, self.message = "running", "running"
            self.result = None
            self._thread = threading.Thread(target=self._run, name="gflow-panel-run", daemon=True)
            self._thread.start()
            return None

    def _runner(self) -> RealtimeRun:
        system, settings, period, devices = self._run_args
        return RealtimeRun(system, settings, period, [self.hook] + devices, policy="skip", speed=self.speed)

    def _begin(self, t0: float) -> None:
        """A run (or a repeat) begins: its log of knob changes starts with the values in force."""
        self.changes = [(t0, key, v) for key, v in self.values.items()]
        self.run_id += 1
        self._wall0 = time.perf_counter()   # the status's real-time factor is this run's

    def _run(self) -> None:
        while True:
            try:
                rt = self.runner.run()
            except Exception as e:  # the runner's own failure: the page says so, the run is over
                with self._lock:
                    self.state, self.message = "failed", f"the run ended with an error: {type(e).__name__}: {e}"
                return
            with self._lock:
                if self.repeat is None or rt.ended != "done" or self.hook.stop_requested:
                    break
                # the repeat's end reached: the same system from t = 0, its knobs' code kept
                self.last_repeat = rt
                self.repeats += 1
                self.runner = self._runner()
                self._begin(self._run_args[1].start)
                self.message = f"running (repeat {self.repeats})"
        with self._lock:
            self.result = rt
            if rt.ended == "interrupted" and self.hook.stop_requested:
                self.state, self.message = "stopped", f"stopped at t = {self.sim_time():.6g} s"
            else:
                self.state = {"done": "done", "failed": "failed"}.get(rt.ended, "stopped")
                self.message = rt.message
            if rt.safety:
                self.message += "; NOT every output could be set to 0: " + "; ".join(rt.safety)
            elif rt.driven:
                self.message += "; every output set to 0"

    def stop(self) -> None:
        """End the run at the next tick (outputs to 0) and wait for it."""
        thread = self._thread
        if self.hook is not None:
            self.hook.stop_requested = True
        if thread is not None:
            thread.join(JOIN_TIMEOUT_S)

    def reset(self) -> str | None:
        """Stop, then run again from t = 0 with the knobs' values as they are."""
        self.stop()
        return self.start()

    # --- knobs ---------------------------------------------------------------------------------
    def set_knob(self, key: str, value: float) -> str | None:
        """Set a knob: compiled now and applied at the next tick of a running loop; returns a refusal, or None."""
        knob = self.knobs[key]
        value = float(value)
        with self._lock:
            try:
                if self.running and self.hook is not None:
                    self.hook.pending.append(self.hook.retuner.prepare({knob.atom: {knob.param: value}}))
                    self.last_compile_s = self.hook.pending[-1].compile_s
                else:
                    Retuner(None, self.checked).prepared(knob.atom, {knob.param: value})
            except KnobError as e:
                return str(e)
            self.values[key] = value
        self._redraw_later()
        return None

    def _drawing(self):
        """(SVG, probes) of the diagram with the knobs' values: its blocks' text shows what the loop has."""
        from .diagram import panel_svg
        with _DRAW_LOCK:
            return panel_svg(self.path, self.checked.signals, sets={**self.sets, **self.values}, target=self.target)

    def _redraw_later(self) -> None:
        """Draw the diagram anew once the knobs have been still for REDRAW_AFTER_S (a slider's drag
        sends many values; a drawing takes a tenth of a second), off the loop's and the server's threads."""
        with self._lock:
            if self._redraw_timer is not None:
                self._redraw_timer.cancel()
            # not a daemon: an interpreter that exits meanwhile waits for the drawing (matplotlib torn
            # down under a drawing thread aborts the process)
            self._redraw_timer = threading.Timer(REDRAW_AFTER_S, self._redraw)
            self._redraw_timer.start()

    def _redraw(self) -> None:
        svg, probes = self._drawing()
        with self._lock:
            self.svg, self.probes = svg, probes
            self.svg_version += 1

    def _applied(self, t: float, swap) -> None:
        """Called by the hook on the loop's thread once a swap is in: the log of knob changes."""
        self.last_apply_s = swap.applied_s
        for (i, p), v in swap.values.items():
            self.changes.append((t, f"{self.checked.atoms[i].info.name}.{p}", v))

    # --- what the page reads -------------------------------------------------------------------
    def rows_since(self, n: int) -> tuple[list, list]:
        sim = getattr(self.runner, "sim", None) if self.runner is not None else None
        if sim is None:
            return [], []
        m = min(len(sim.times), len(sim.rows))
        return sim.times[n:m], sim.rows[n:m]

    def sim_time(self) -> float:
        sim = getattr(self.runner, "sim", None) if self.runner is not None else None
        return sim.times[-1] if sim is not None and sim.times else 0.0

    def status(self) -> dict:
        """The run's state, simulated and wall time, real-time factor, overruns, lateness and links."""
        out = {"state": self.state, "message": self.message, "t": self.sim_time(), "stop": self.settings["stop"],
               "period_s": self.period_s, "run": self.run_id, "compile_s": self.last_compile_s,
               "apply_s": self.last_apply_s, "changes": max(0, len(self.changes) - len(self.values))}
        r = self.runner
        if r is None:
            return out
        ticks = r.ticks
        wall = (r.wall_s if not self.running and r.wall_s else time.perf_counter() - self._wall0)
        out.update(wall=wall, rtf=(out["t"] - r.start) / wall if wall > 0 else math.nan, ran=ticks.ran,
                   planned=ticks.planned, overruns=ticks.overruns, skipped=ticks.skipped)
        n = min(len(ticks.t_actual), len(ticks.t_nominal))  # the loop may be between its two appends
        late = (np.asarray(ticks.t_actual[max(0, n - RECENT_TICKS):n], float)
                - np.asarray(ticks.t_nominal[max(0, n - RECENT_TICKS):n], float))
        if late.size:
            out["late_p99"] = float(np.percentile(late, 99))
            out["late_max"] = float(late.max())
        links = []
        for d in getattr(self, "devices_bound", ()):
            ls = getattr(d, "link_stats", None)
            if ls is not None:
                links.append(dict(name=d.name, frames=ls.frames, retries=ls.retries, timeouts=ls.timeouts,
                                  rtt_ms=ls.rtt_mean_s * 1e3))
        out["links"] = links
        return out

    # --- downloads -----------------------------------------------------------------------------
    def log_result(self):
        """What the current (or last) run logged, with t_actual, lateness and one column per knob."""
        from ..results import Result
        times, rows = self.rows_since(0)
        res = Result.from_rows(self.log_names, times, rows, name=self.checked.diagram.name)
        n = len(res.t)
        ta = np.full(n, math.nan)
        got = list(self.runner.t_actual[:n]) if self.runner is not None else []
        ta[:len(got)] = got
        res.extra = {"t_actual": ta, "lateness": ta - res.t}
        units = {k: u for k, u in self.units.items() if k in res.data}
        units.update(t_actual="s", lateness="s")
        self._knob_columns(res, units)
        return res

    def _knob_columns(self, res, units: dict) -> None:
        """One column per knob in res.extra, the value in force at each row (from self.changes); res.units = units."""
        n = len(res.t)
        for key in self.knobs:
            col = np.full(n, self.values[key] if not self.changes else math.nan)
            for t, k, v in self.changes:
                if k == key:
                    col[res.t >= t - 1e-12] = v
            res.extra[key] = col
            if self.knobs[key].unit:
                units[key] = self.knobs[key].unit
        res.units = units

    def write_csv(self, path: str) -> str:
        return self.log_result().write(path)

    def diagram_text(self) -> str:
        """The diagram file with the knobs' current values written in."""
        from .writeback import with_values
        with open(self.path, encoding="utf-8") as f:
            text = f.read()
        moved = {k: v for k, v in self.values.items() if v != self.knobs[k].value}  # the rest stays as written
        return with_values(text, self.path, moved)
