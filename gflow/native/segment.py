"""The C backend of a Simulation: which backend a run takes, and the driver of the C loop's segments.

    choice = choose(system, settings, backend="auto")   # Choice(loop or None, line for the summary)
    native = choice.make(sim)                           # a Simulation's NativeLoop
    kind, t, x, k1, K, t_cap, trial = native.run(t, x, k1, t_end)

`run` hands the C loop (gflow.native.loop) the state, the first stage and where the next event
the Python loop knows could be due (EventClock: sample hits, breakpoints; the command's end);
the C integrates whole steps up to it, logging on the log grid, and stops; `run` then gives its
counts to the RunStats, its step to the controller, its rows to the Simulation's log and its
log position to the LogGrid, and says how the Python loop goes on:

- "events": a step was committed at t; the events at t are the Python loop's (K: its stages);
- "start": no step committed since the events at t; k1 is the first stage of the step ahead;
- "trial": an accepted step not committed, trial = (h, t_new, x_new, K, t_cap): the Python loop
  finishes it (a mode switch located inside it, a NaN diagnosed, a row not finite);
- "stuck": the counts say the run is stuck on a switch (trial as above; the error is raised).

A batch (Simulation(batch=B)) runs the same loop over its variants, one step for all; a single
run's log takes the C's rows as arrays (gflow.native.column). The backend is chosen once per
system and method (cached in the system; a knob that swaps the system's code, gflow.panel, makes
the C out of date: the run goes on in Python).
"""

from __future__ import annotations

import ctypes
import math
import os
import struct
from dataclasses import dataclass

import numpy as np

from ..errors import UsageError
from ..modelocate import switching_blocks
from ..runstats import MAX_MIN_STEP_TIMES
from ..samplegrid import HIT_TOL
from . import loop as L
from .column import Column

BACKENDS = ("auto", "c", "python")
MAX_BUFFER_ROWS = 65536  # the log buffer holds at most so many rows (more when one step logs more)
BUFFER_VALUES = 1 << 22  # ... and at most so many values (a batch's rows are long)
FEW_ROWS = 8  # fewer rows than this from a segment join the log as Python floats, more as one array
CHUNK_STEPS = 1 << 16  # at most this many steps in C without a return (progress None)
_ST_IN = len(L.ST_FIELDS)  # the counts; the times forced at min_step follow
_S_IN, _ST = struct.Struct("11d"), struct.Struct(f"{_ST_IN}d")  # packed straight into S and ST (fast)
_ROOM, _NO_ROOM = L.STOP["room"], L.STOP["no_room"]
assert L.S_FIELDS[:11] == ("T", "T_EV", "GUARD", "NEXT_BP", "H", "J", "LOG_K", "LOG_NEXT", "N_ROWS", "CAP",
                           "PROGRESS_LEFT") and L.ST_FIELDS[9:12] == ("TINY_RUN", "FORCED_ROOM", "FORCED_NEW")


def default_backend() -> str:
    """$GFLOW_BACKEND when it names a backend, else auto."""
    b = os.environ.get("GFLOW_BACKEND", "").strip().lower()
    return b if b in BACKENDS else "auto"


@dataclass
class Choice:
    """The backend a run takes: lib (the loaded C, or None: Python) and the summary's line."""

    lib: object
    line: str
    why: str = ""  # why not C
    la: np.ndarray | None = None  # a batch: the swept values, (variants, n_la)

    @property
    def native(self) -> bool:
        return self.lib is not None

    def make(self, sim) -> "NativeLoop":
        return NativeLoop(self.lib, sim, self.la)


def why_not(system, tab, batch: int | None) -> str:
    """'' or why the C loop cannot run this system with this method (a refusal naming the block)."""
    from ..solvers import ButcherTableau
    if not isinstance(tab, ButcherTableau):
        return f"solver {tab.name} is not an explicit Runge-Kutta tableau"
    if tab.adaptive and tab.P is None:
        return f"solver {tab.name} has no continuous extension in C"
    plan = system.plan
    if plan.major:
        atoms = plan.checked.atoms
        names = ", ".join(f"'{atoms[i].info.name}' ({atoms[i].info.block.type_name})" for i in list(plan.major)[:3])
        return f"block {names} updates after every step"
    if system.namespace.get("LOOPS") is not None:
        return "an algebraic loop (solved by Newton's method in Python)"
    return ""


def functions_source(system):
    """The system's C functions (gflow.native.emit's NativeSource), or the Refusal naming the blocks without one."""
    from . import emit
    return emit.native_source(system)


def choose(system, settings, backend: str | None = None, batch: int | None = None) -> Choice:
    """The backend of a run: C where the system has a C form, a compiler exists and the method is a
    tableau (auto and c); Python otherwise (auto, said in the line) or UsageError (c)."""
    backend = backend or getattr(system, "backend", None) or default_backend()
    if backend not in BACKENDS:
        raise UsageError(f"backend '{backend}': choose one of {', '.join(BACKENDS)}")
    if backend == "python":
        return Choice(None, "backend: python")
    key = ("native", settings.tableau.name, batch)
    gen, made = system._hits.get(key, (None, None))
    if made is None or gen is not system.generator:  # a knob swaps the generator (gflow.panel)
        made = _choose(system, settings, batch)
        system._hits[key] = (system.generator, made)
    if not made.native and backend == "c":
        raise UsageError(f"--backend c: this run cannot take the C backend: {made.why}\n"
                         "  fix: use --backend auto (or python), which runs it in Python")
    return made


def run_source(system, tab) -> str:
    """The whole C a run of system with tab compiles (its functions, then the loop), or the refusal as a comment."""
    why = why_not(system, tab, None)
    got = functions_source(system) if not why else None
    if why or not got:
        return f"/* no C loop: {why or got} */\n"
    return got.c_source + L.loop_source(tab, system.plan.n_x, len(system.log_names))


def _choose(system, settings, batch: int | None) -> Choice:
    from . import build
    tab = settings.tableau
    why = why_not(system, tab, batch)
    if not why and build.compiler() is None:
        why = "no C compiler found (set CC, or install cc, gcc or clang)"
    source, la = "", None
    if not why:
        got = functions_source(system)
        if got:
            source, la = got.c_source, got.la
        else:
            why = str(got)
    lib = None
    if not why:
        try:
            lib = build.load(source + L.loop_source(tab, system.plan.n_x, len(system.log_names)))
        except build.BuildError as e:
            why = f"the C compiler failed: {str(e).splitlines()[0]}"
    if why:
        return Choice(None, f"backend: python ({why})", why)
    return Choice(lib, "backend: c", la=la)


def _addr(a: np.ndarray) -> int:
    return a.ctypes.data


class NativeLoop:
    """The C loop of one Simulation: its buffers, and the Simulation's objects it keeps in step.

    A batch of B variants: x (n_x, B) in the Python loop, (B, n_x) here (each variant's state
    contiguous, as gf_rhs reads it); its held values (a float for all or one per variant) and
    modes (n_m, B) copied per variant before each segment; its swept values (B, n_la) once."""

    def __init__(self, lib, sim, la=None):
        self.sim = sim
        system, s, tab = sim.system, sim.settings, sim._tab
        self.n, self.stages, self.n_log = system.plan.n_x, tab.stages, len(system.log_names)
        self.fn = lib.gf_segment
        self.fn.restype = ctypes.c_int
        self.fn.argtypes = [ctypes.c_void_p] * 11
        self.gen = system.generator  # a knob swaps it (gflow.panel): the C is then out of date
        self.adaptive = tab.adaptive
        self.batch = sim._alive is not None
        B = self.B = len(sim._alive) if self.batch else 1
        n, n_h, n_m = self.n, len(system.H), system.plan.n_m
        self.S = np.zeros(len(L.S_FIELDS))
        self.X = np.zeros((B, max(n, 1)))
        self.XN = np.zeros((2 * B, max(n, 1)))  # the new states, then the dense output's scratch
        self.K = np.zeros((B, self.stages, max(n, 1)))
        self.ST = np.zeros(L.ST_SIZE)
        self.S_bytes, self.ST_bytes = memoryview(self.S).cast("B"), memoryview(self.ST).cast("B")
        self.H = np.zeros((B if self.batch else 1, max(n_h, 1)))
        self.Hlist = system.H
        self.Msys = system.M if n_m else None
        # a single run's modes are the system's own array; a batch's (n_m, B) are copied per variant
        self.M = system.M if n_m and not self.batch else np.zeros((B, max(n_m, 1)))
        self.LA = None if la is None else np.ascontiguousarray(la, dtype=float)
        self.ALIVE = np.ones(B) if self.batch else None
        log = sim._log
        P = np.zeros(len(L.P_FIELDS))
        p = L.P
        P[p["RTOL"]], P[p["ATOL"]], P[p["TOL"]] = s.rtol, s.atol, sim.tol
        if tab.adaptive:
            P[p["MIN_STEP"]], P[p["MAX_STEP"]] = s.min_step, s.max_step
            h_max = s.max_step
        else:
            P[p["F_T0"]], P[p["F_STEP"]] = s.start, s.step
            h_max = s.step
        P[p["L_T0"]], P[p["L_TF"]], P[p["L_DT"]] = log.t0, log.tf, log.dt
        P[p["L_NGRID"]], P[p["L_N"]] = log.n_grid, log.n
        P[p["TINY_LIMIT"]] = sim.stats.tiny_limit
        P[p["STUCK_RAISES"]] = 1.0 if switching_blocks(system.plan) else 0.0
        P[p["MODES"]] = 1.0 if system.mode_check is not None else 0.0
        P[p["B"]], P[p["NM"]] = B, max(n_m, 1)
        P[p["NH"]] = max(n_h, 1) if self.batch else 0
        P[p["NLA"]] = 0 if self.LA is None else self.LA.shape[1]
        self.P = P
        self.row_len = 1 + B * self.n_log
        per_step = min(h_max / log.dt, 1e9) + 4
        rows = min(MAX_BUFFER_ROWS, log.n + 2, max(64, BUFFER_VALUES // self.row_len))
        self._rows(int(max(rows, 2 * per_step)))
        rates = sim._clock.grids
        self.margin = max([sim.tol] + [HIT_TOL * g.period for g in rates])
        self.modes = sim._modes if system.mode_update is not None else None
        if not self.batch:  # the log's columns take the C's rows as blocks
            sim.times, sim.rows = Column(sim.times), Column(sim.rows)
        from ..simulate import PROGRESS_STEPS
        self.every = PROGRESS_STEPS

    def _rows(self, cap: int) -> None:
        self.ROWS = np.zeros((cap, self.row_len))
        self.cap = float(cap)
        self.args = self._pointers()

    def _pointers(self):
        opt = [0 if a is None else _addr(a) for a in (self.LA, self.ALIVE)]
        return (_addr(self.S), _addr(self.P), _addr(self.X), _addr(self.K), _addr(self.XN), _addr(self.ROWS),
                _addr(self.H), _addr(self.M), _addr(self.ST), *opt)

    @property
    def current(self) -> bool:
        """Whether the C still computes what the system's Python functions do (no knob swapped them)."""
        return self.sim.system.generator is self.gen

    def run(self, t: float, x, k1, t_end: float):
        sim = self.sim
        S = self.S
        stats, control, clock, log = sim.stats, sim._control, sim._clock, sim._log
        tol, n = sim.tol, self.n
        # where the next event could be due (the Python loop's from there): clock.next_event but the log
        next_hit, next_bp = clock.next_hit, clock.next_bp
        t_ev = next_hit
        if next_bp < t_ev:
            t_ev = next_bp
        if t_end < t_ev:
            t_ev = t_end
        guard = min(t_end - tol, next_bp - tol, next_hit - self.margin)
        progress = sim.progress
        # back to Python every so many steps, so that a Ctrl-C ends even a run without progress reports
        every = getattr(progress, "every", None) or self.every   # a StepGuard alone asks for fewer calls
        left = (every - stats.steps % every) if progress is not None else CHUNK_STEPS
        ctl = control.h if self.adaptive else control.j
        # S_FIELDS' first ones: T, T_EV, GUARD, NEXT_BP, H, J, LOG_K, LOG_NEXT, N_ROWS, CAP, PROGRESS_LEFT
        _S_IN.pack_into(self.S_bytes, 0, t, t_ev, guard, next_bp, ctl, ctl, log.k, log.next_t, 0.0, self.cap, left)
        self._put(x, k1, stats)
        why = self.fn(*self.args)
        while why == _NO_ROOM:  # one step logs more rows than the buffer holds
            self._rows(int(2 * S[L.S["NEED"]]) + 8)
            why = self.fn(*self.args)
        self._take_stats(stats)
        # the C's positions back into the Python loop's objects
        (t, _, _, _, h, j, log_k, log_next, rows, _, _, h_try, t_new, t_cap, _, committed, progress_due,
         _) = S.tolist()
        if self.adaptive:
            control.h = h
        else:
            control.j = int(j)
        log.k, log.next_t = int(log_k), log_next
        if rows:
            self._take_rows(int(rows))
        x = self._out(self.X, n)
        modes = self.modes
        if committed and modes is not None:  # the C's events at each step's end: the modes as they left them
            modes.changed = False
            modes.checked = self.adaptive and why in L.COMMITTED
        if why in L.COMMITTED:
            if progress_due and progress is not None:
                progress(t, stats)
            # the step's last stage (FSAL's next k1); the events at t are the Python loop's
            return "events", t, x, None, [self._out(self.K[:, -1], n)], t_cap, None
        if why == _ROOM:
            return "start", t, x, self._out(self.K[:, 0], n), None, math.inf, None
        K = [self._out(self.K[:, i], n) for i in range(self.stages)]
        trial = (h_try, t_new, self._out(self.XN[:self.B], n), K, t_cap)
        if why in L.TRIAL:
            return "trial", t, x, None, K, t_cap, trial
        if why == L.STOP["stuck"]:
            return "stuck", t, x, None, K, t_cap, trial
        raise RuntimeError(f"the C loop stopped for an unknown reason ({why})")

    def _put(self, x, k1, stats) -> None:
        """The state, the first stage, the held values, the modes, which variants run and the counts, in."""
        n = self.n
        if self.batch:
            self.X[:, :n] = x.T
            self.K[:, 0, :n] = k1.T
            for k, held in enumerate(self.Hlist):  # a float for every variant, or one per variant
                self.H[:, k] = held
            if self.Msys is not None:
                self.M[:, :] = self.Msys.T
            self.ALIVE[:] = self.sim._alive
        else:
            self.X[0, :n] = x
            self.K[0, 0, :n] = k1
            if self.Hlist:
                self.H[0, :len(self.Hlist)] = self.Hlist
        _ST.pack_into(self.ST_bytes, 0, stats.steps, stats.rejected, stats.nfev, stats.min_step_used,
                      stats.max_step_used, stats.forced_at_min_step, stats.last_rejected_t, stats.tiny_steps,
                      stats.chatter_t, stats.tiny_run, MAX_MIN_STEP_TIMES - len(stats.forced_times), 0.0)

    def _take_stats(self, stats) -> None:
        """The C's counts into the RunStats."""
        v = _ST.unpack_from(self.ST_bytes, 0)
        stats.steps, stats.rejected, stats.nfev = int(v[0]), int(v[1]), int(v[2])
        stats.min_step_used, stats.max_step_used, stats.forced_at_min_step = v[3], v[4], int(v[5])
        stats.last_rejected_t, stats.tiny_steps, stats.chatter_t, stats.tiny_run = v[6], int(v[7]), v[8], int(v[9])
        if v[11]:
            stats.forced_times.extend(self.ST[_ST_IN:_ST_IN + int(v[11])].tolist())

    def _take_rows(self, rows: int) -> None:
        """The rows the C logged into the Simulation's log: a tuple of floats, a batch's of arrays over its variants."""
        sim = self.sim
        if self.batch:
            sim.times.extend(self.ROWS[:rows, 0].tolist())
            block = self.ROWS[:rows, 1:].reshape(rows, self.B, self.n_log).transpose(0, 2, 1).copy()
            sim.rows.extend(map(tuple, block))
        elif rows < FEW_ROWS:  # a row or two between events: as the Python loop appends them
            for r in self.ROWS[:rows].tolist():
                sim.times.append(r[0])
                sim.rows.append(tuple(r[1:]))
        else:  # kept as arrays (gflow.native.column)
            block = self.ROWS[:rows].copy()
            sim.times.add(block[:, 0])
            sim.rows.add(block[:, 1:])

    def _out(self, a: np.ndarray, n: int) -> np.ndarray:
        """A copy of a (B, n) buffer as the Python loop holds it: (n,) for a single run, (n, B) for a batch."""
        return a[:, :n].T.copy() if self.batch else a[0, :n].copy()
