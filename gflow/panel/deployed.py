"""The panel's deployed target: the diagram compiled into the Nano's firmware (`gflow run --target
deployed`), the board as the loop and this computer as its front panel.

    s = DeployedSession("diagrams/maglev_pid_deployed.yaml", devices={"nano": "sim"})
    s.start()                    # the image built (or taken from the cache), loaded, the loop started
    s.set_knob("pid.kp", 8.0)    # DeployedModel.retune -> the slots written on the running board
    times, rows = s.rows_since(0)
    s.stop()                     # the board's loop stopped, every output 0 (nano=sim: its pins read back)

The page reads it as it reads a Session (gflow.panel.session): the same knobs (the hardware
variant's tunable parameters, or the `panel:` section's), scopes, drawing and downloads. One
thread owns the board: it reads the stream, writes the knobs' slots, asks for the board's status
twice a second (which feeds its host-silence watch too) and stops it. A knob's value is written
into the running image's parameter slots, no rebuild; a value that changes the image's statements
(E465) is refused with the reason. `panel: repeat: T` stops the board's loop at T and starts it
again (its states reset, its parameters kept): two frames on the wire; the plant itself (the
simulated beam, a rig) is not reset.
"""

from __future__ import annotations

import collections
import math
import tempfile
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from ..errors import DiagnosticSink, DiagramError, GflowError
from .session import JOIN_TIMEOUT_S, PANEL_STOP_S, Session

STATUS_EVERY_S = 0.5      # the board's status this often; a sync every HEARTBEAT_S between (its host-silence watch)
SILENT_ROWS_S = 2.0       # no row for this long: ask the board what happened (a loaded machine stalls the pty)
POLL_S = 0.02
RATE_WINDOW_S = 1.0       # the rows/s on the page: over this much wall-clock time


def _connection():
    """gflow.deploy.run's board-and-simulated-chip session, with the harness's pin CSV written less often
    (a panel may run for minutes; each duty change still writes a row, so the last row is the stop's)."""
    from ..deploy.run import BoardConnection

    class Connection(BoardConnection):
        record_period_s = 0.01
    return Connection


class DeployedSession(Session):
    """One deployed diagram on the panel: checked and emitted once (refusals before the server starts),
    built at the first start (cached), run on the board from the page."""

    def __init__(self, path: str, *, devices: dict | None = None, settings: dict | None = None,
                 sets: dict | None = None, stop: float | None = None, method: str | None = None):
        from ..deploy.run import decimation, prepare, sim_options
        from .spec import check_panel
        self.path, self.target, self.speed = path, "deployed", 1.0
        self.devices = dict(devices or {})
        self.settings = {k: v for k, v in (settings or {}).items() if v is not None}
        self.settings["stop"] = float(stop) if stop is not None else self.settings.get("stop", PANEL_STOP_S)
        self.sets, self.method = dict(sets or {}), method
        _require_hardware_part(path, self.settings, self.sets)
        checked, model, _, _, _, self.device_name, self.cfg = prepare(
            path, devices=self.devices, settings=self.settings, sets=self.sets, set_at=[], method=method)
        if self.cfg.port == "sim" or self.cfg.port.startswith("sim?"):
            sim_options(self.cfg.port)              # a mistake in it now, not at start
        self.warnings = []
        self.checked, self.diagram, self.model = checked, checked.diagram, model
        psink = DiagnosticSink()
        self.panel = check_panel(checked.diagram, checked, psink)
        psink.raise_if_errors()
        self.repeat = self.panel.repeat
        self.knobs = {k.key: k for k in self.panel.knobs}
        self.values = {k.key: k.initial for k in self.panel.knobs}
        moved = {k: v for k, v in self.values.items() if v != self.knobs[k].value}
        if moved:
            model.retune({**self.sets, **moved})     # a panel value that needs a rebuild: refused now
        self.rate = model.rate_hz
        self.decimation = decimation(self.rate, len(model.log_names))
        self.period_s = self.decimation / self.rate   # a row's period: the page's scopes thin by it
        self.log_names = list(model.log_names)
        self.units = dict(checked.units)
        self.svg_version = 0
        self._redraw_timer: threading.Timer | None = None
        self.svg, probes = self._drawing()
        self.probes = [p for p in probes if p.signal in self.log_names]   # the board logs only these
        self.changes: list[tuple[float, str, float]] = []
        self.last_compile_s = self.last_apply_s = math.nan
        self.run_id, self.repeats, self.last_repeat = 0, 0, None
        self.state, self.message = "idle", "press start (the image is built at the first start, then cached)"
        self.result = None
        self.image = None
        self.board_status = None
        self._times: list[float] = []
        self._rows: list[tuple] = []
        self._pending: collections.deque = collections.deque()
        self._stop_requested = False
        self._thread: threading.Thread | None = None
        self._lock = threading.RLock()
        self._wall0 = 0.0
        self._counts = dict(rows=0, missing=0, dropped=0)
        self._recent: collections.deque = collections.deque()    # (wall, rows so far): rows/s

    def _drawing(self):
        from .diagram import panel_svg
        from .session import _DRAW_LOCK
        with _DRAW_LOCK:
            return panel_svg(self.path, self.checked.signals, sets={**self.sets, **self.values}, target="hardware")

    def _redraw(self) -> None:
        svg, probes = self._drawing()
        with self._lock:
            self.svg, self.probes = svg, [p for p in probes if p.signal in self.log_names]
            self.svg_version += 1

    # --- running -------------------------------------------------------------------------------
    def start(self) -> str | None:
        """Emit with the knobs' values, then (on the board's thread) build or take the image from the
        cache, load it, start the loop and stream it; returns a problem's text, or None."""
        from ..deploy.run import prepare
        with self._lock:
            if self.running:
                return None
            try:
                _, model, rebuilt, slots, _, _, _ = prepare(
                    self.path, devices=self.devices, settings=self.settings, sets={**self.sets, **self.values},
                    set_at=[], method=self.method)
            except (GflowError, ValueError) as e:
                self.state, self.message = "failed", str(e)
                return str(e)
            self.model = model
            self._stop_requested = False
            self._pending.clear()
            self._counts = dict(rows=0, missing=0, dropped=0)
            self._recent.clear()
            self.repeats, self.result, self.board_status = 0, None, None
            self._begin_run()
            self.state, self.message = "starting", "building the image (or taking it from the cache)"
            self._thread = threading.Thread(target=self._run, args=(model, slots, rebuilt), name="gflow-panel-board",
                                            daemon=True)
            self._thread.start()
            return None

    def _begin_run(self) -> None:
        """A run (or a repeat) begins: new rows, and its knob log starts with the values in force."""
        with self._lock:
            self._times, self._rows = [], []
            self.changes = [(0.0, key, v) for key, v in self.values.items()]
            self.run_id += 1
            self._wall0 = time.perf_counter()

    def _run(self, model, slots: dict, rebuilt: bool) -> None:
        from ..deploy.board import BoardError
        from ..deploy.image import build
        from ..deploy.run import check_board, host_silence_ms
        ended, message, safety, driven = "failed", "", [], False
        with tempfile.TemporaryDirectory(prefix="gflow-panel-deployed-") as tmp:
            conn = None
            try:
                image = self.image = build(model.header, model.c_source)
                how = ("built" if image.built else "from the cache") + (
                    "; rebuilt: a --set value changes its statements" if rebuilt else "")
                self.message = f"loading image {image.model_id} ({how}) on '{self.device_name}' ({self.cfg.port})"
                conn = _connection()(self.cfg.port, image, self.cfg, quiet=True, workdir=Path(tmp))
                board = conn.open()
                check_board(board, image, model)
                if slots:
                    board.set_params(slots)
                self._on_board = {**_base(model), **slots}
                start = dict(decimation=self.decimation, silence_ms=host_silence_ms(self.cfg),
                             on_silent=self.cfg.on_host_silent)
                if self._stop_requested:       # stop pressed while the image was built or loaded
                    raise _StoppedEarly
                board.start(**start)
                driven = True
                self._begin_run()   # t = 0 is the board's first tick
                with self._lock:
                    self.state = "running"
                    self.message = (f"running on the board at {self.rate:g} Hz, image {image.model_id} ({how}), "
                                    f"{image.flash:,} B flash; a row every "
                                    + ("tick" if self.decimation == 1 else f"{self.decimation} ticks"))
                ended, message = self._loop(board, start)
                try:
                    self._status(board)      # the last figures, before the stop
                except BoardError:
                    pass
            except _StoppedEarly:
                ended, message = "stopped", "stopped before the loop started"
            except (BoardError, OSError, RuntimeError, TimeoutError) as e:
                ended, message = "failed", str(e)
            except Exception as e:   # anything else ends the run too, said on the page (the board stopped below)
                ended, message = "failed", f"the run ended with an error: {type(e).__name__}: {e}"
            finally:
                if conn is not None:
                    safety = conn.close()
        with self._lock:
            self.state = {"done": "done", "stopped": "stopped"}.get(ended, "failed")
            self.message = message
            if safety:
                self.message += "; NOT every output could be set to 0: " + "; ".join(safety)
            elif driven:
                self.message += "; every output set to 0" + (" (the simulated pins read 0)"
                                                              if self._is_sim() else "")
            self.result = SimpleNamespace(result=self.log_result(), ended=ended, message=self.message,
                                          summary=self._summary)

    def _is_sim(self) -> bool:
        return self.cfg.port == "sim" or self.cfg.port.startswith("sim?")

    def _loop(self, board, start: dict) -> tuple[str, str]:
        """Stream rows, write knob changes, repeat, watch; (ended, message) when stopped or failed."""
        from ..deploy.board import CMD_SYNC, BoardError
        from ..deploy.run import HEARTBEAT_S, silent_board
        stop_tick = round(self.settings["stop"] * self.rate)
        repeat_tick = round(self.repeat * self.rate) if self.repeat else None
        last = -1
        last_status = last_row_at = last_beat = time.monotonic()
        while True:
            time.sleep(POLL_S)
            now = time.monotonic()
            got = board.rows()
            if got:
                last_row_at = now
                last = self._take(got, min(stop_tick, repeat_tick or stop_tick), last)
            try:
                while self._pending:
                    self._write(board, *self._pending.popleft())
                if self._stop_requested:
                    return "stopped", f"stopped at t = {max(last, 0) / self.rate:.3f} s"
                if last >= stop_tick:
                    return "done", f"stopped at t = {stop_tick / self.rate:g} s (--stop)"
                if repeat_tick is not None and last >= repeat_tick:
                    board.stop()                        # outputs 0 for the two frames' time
                    self._note_status(board.status())
                    board.start(**start)               # the model's states reset, its slots kept
                    with self._lock:
                        self.last_repeat = SimpleNamespace(result=self.log_result())
                        self.repeats += 1
                        self._begin_run()
                        self.message = f"running (repeat {self.repeats})"
                    last, last_row_at = -1, time.monotonic()
                    continue
                if now - last_status >= STATUS_EVERY_S:
                    self._status(board)
                    last_status = last_beat = now
                elif now - last_beat >= HEARTBEAT_S:     # the board's host-silence watch is fed
                    board.request(CMD_SYNC)
                    last_beat = now
                if now - last_row_at > SILENT_ROWS_S:
                    return silent_board(self._status(board), last, SILENT_ROWS_S)
            except BoardError as e:
                return "failed", f"the board stopped answering at t = {max(last, 0) / self.rate:.3f} s: {e}"

    def _take(self, got: list, limit: int, last: int) -> int:
        """The rows up to tick `limit` into the log; counts the rows missing (ticks skipped by the stream)."""
        rate, dec = self.rate, self.decimation
        times, rows = [], []
        for tick, values in got:
            if tick > limit:
                break
            if last >= 0:
                self._counts["missing"] += max(0, (tick - last) // dec - 1)
            times.append(tick / rate)
            rows.append(values)
            last = tick
        self._times.extend(times)     # the rows first, then the times: rows_since reads up to the shorter
        self._rows.extend(rows)
        self._counts["rows"] += len(rows)
        self._recent.append((time.monotonic(), self._counts["rows"]))
        while len(self._recent) > 2 and self._recent[1][0] < self._recent[-1][0] - RATE_WINDOW_S:
            self._recent.popleft()
        return last

    def _write(self, board, key: str, value: float, new: dict) -> None:
        """A knob's slots on the board (those that differ from what it has), logged at the next tick."""
        full = {**_base(self.model), **new}
        diff = {i: v for i, v in full.items() if self._on_board.get(i) != v}
        t0 = time.perf_counter()
        if diff:
            board.set_params(diff)
        self.last_apply_s = time.perf_counter() - t0
        self._on_board.update(diff)
        with self._lock:      # the board answers between two rows: the first after its answer has the value
            self.changes.append(((max(board.answer_tick, 0) + 1) / self.rate, key, value))

    def _status(self, board):
        st = board.status()
        self._note_status(st)
        return st

    def _note_status(self, st) -> None:
        self.board_status = st
        self._counts["dropped"] = st.rows_dropped

    def stop(self) -> None:
        """Stop the board's loop (every output 0) and wait for it."""
        self._stop_requested = True
        thread = self._thread
        if thread is not None:
            thread.join(JOIN_TIMEOUT_S)

    # --- knobs ---------------------------------------------------------------------------------
    def set_knob(self, key: str, value: float) -> str | None:
        """A knob's new slots (DeployedModel.retune), written on the running board by its thread at once;
        a value that needs a rebuild, or one the block refuses, is refused (the text returned)."""
        value = float(value)
        with self._lock:
            t0 = time.perf_counter()
            try:
                new = self.model.retune({**self.sets, **self.values, key: value})
            except (GflowError, ValueError) as e:
                text = str(e)
                if isinstance(e, DiagramError) and "E465" in text:
                    text += ("\n  on the panel: the running image takes new values, not new statements; give "
                             "the value with --set when starting gflow panel (the image is then built with it)")
                return text
            self.last_compile_s = time.perf_counter() - t0
            self.values[key] = value
            if self.running:
                self._pending.append((key, value, new))
        self._redraw_later()
        return None

    # --- what the page reads -------------------------------------------------------------------
    def rows_since(self, n: int) -> tuple[list, list]:
        times, rows = self._times, self._rows
        m = min(len(times), len(rows))
        return times[n:m], rows[n:m]

    def sim_time(self) -> float:
        times = self._times
        return times[-1] if times else 0.0

    def rows_per_s(self) -> float:
        r = self._recent
        if len(r) < 2 or r[-1][0] <= r[0][0]:
            return math.nan
        return (r[-1][1] - r[0][1]) / (r[-1][0] - r[0][0])

    def status(self) -> dict:
        """State, the board's time, its ticks, overruns and longest tick, the rows received, lost, a second."""
        t = self.sim_time()
        wall = time.perf_counter() - self._wall0 if self._wall0 else 0.0
        out = {"state": self.state, "message": self.message, "t": t, "stop": self.settings["stop"],
               "period_s": self.period_s, "run": self.run_id, "compile_s": self.last_compile_s,
               "apply_s": self.last_apply_s, "changes": max(0, len(self.changes) - len(self.values)), "links": []}
        if self.running and self.state == "running" and wall > 0:
            out["rtf"] = t / wall
        st, c = self.board_status, self._counts
        board = {"rows": c["rows"], "rows_s": self.rows_per_s(), "dropped": c["dropped"],
                 "lost": max(0, c["missing"] - c["dropped"]), "period_cycles": 16e6 / self.rate}
        if st is not None:
            board.update(ticks=st.ticks, overruns=st.overruns, longest=st.max_tick_cycles, board_state=st.state)
        if self.image is not None:
            board["image"] = self.image.model_id
        out["board"] = board
        return out

    def _summary(self) -> str:
        st, c = self.board_status, self._counts
        lines = [f"deployed panel run of model {self.image.model_id if self.image else '?'} on '{self.device_name}':"]
        if st is not None:
            lines.append(f"  board: {st.ticks:,} ticks, {st.overruns} overruns, longest tick {st.max_tick_cycles:,} "
                         f"cycles of {16e6 / self.rate:,.0f}")
        lines.append(f"  log: {c['rows']:,} rows, {c['dropped']} dropped on the board, "
                     f"{max(0, c['missing'] - c['dropped'])} lost on the link; {self.repeats} repeats")
        return "\n".join(lines)

    # --- downloads -----------------------------------------------------------------------------
    def log_result(self):
        """What the current (or last) run logged (t = tick / rate), with one column per knob."""
        from ..results import Result
        times, rows = self.rows_since(0)
        res = Result.from_rows(self.log_names, times, rows, name=self.checked.diagram.name)
        res.extra = {}
        self._knob_columns(res, {k: u for k, u in self.units.items() if k in res.data})
        return res


class _StoppedEarly(Exception):
    pass


def _base(model) -> dict[int, float]:
    """The slots' values the image was built with (float32, as the board holds them)."""
    return {i: float(np.float32(v)) for i, (_, _, v) in model.params.items()}


def _require_hardware_part(path: str, settings: dict, sets: dict) -> None:
    """A diagram with no device and no hardware: entry has nothing to deploy: E462 at its first line."""
    from ..api import check
    from ..errors import Pos
    from ..hardware.device_config import collect_entries
    sink = DiagnosticSink()
    diagram, checked, _ = check(path, target="hardware", settings=settings, set=sets, sink=sink)
    sink.raise_if_errors()
    if collect_entries(diagram, "hardware") or any(a.info.block.hardware for a in checked.atoms):
        return
    out = DiagnosticSink()
    out.error(getattr(diagram, "pos", None) or Pos(path, 1, 1), "E462",
              f"'{checked.diagram.name}' has no hardware part to deploy",
              why="--target deployed compiles the diagram's hardware variant into the board's firmware: its "
                  "devices: entry and the blocks that meet the rig (analog_in, pwm_out, in a hardware: entry)",
              fix="give the diagram a devices: entry and hardware: swaps (diagrams/maglev_pid_deployed.yaml), "
                  "or use --target simulation")
    out.raise_if_errors()
