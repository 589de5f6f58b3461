"""gflow's two backends (C, Python) against the hand-written C loop, Python floats and the peers, in one run.

    python benchmarks/bench_native.py [--repeat 5] [--variants 1000] [--ticks 2000] [--skip-slow] [--no-startup]

The maglev PID loop of diagrams/maglev_pid.yaml (plant 337.5/(s^2+8.1s+5994), PID kp 6.55,
ki 149.36, kd 0.022 with its derivative filter n = 1e4, +-12 V saturation, unit step), 0..2 s:
  (a) 20,000 RK4 steps of 1e-4 s, y logged every 1 ms
  (b) Dormand-Prince rk45 at rtol 1e-6, atol 1e-9 (steps at most 0.04 s)
  (c) a sweep of --variants variants (kp from 2 to 10), RK4 as (a): gflow's batch
  (d) a real-time tick: the loop advanced 1 ms at a time (Simulation.advance_to + events, as
      gflow.hardware.realtime does, no board, no pacing), the cost of one tick, median of 2,000
  (e) start-up: a whole `gflow run diagrams/maglev_pid.yaml` process against `python -c "import numpy"`
The runners: the same closed loop written by hand in C (compiled with the machine's cc -O2,
called through ctypes, the call included), a hand loop of Python floats, scipy's solve_ivp
on a hand-written right-hand side, pycollimator (JAX; jit excluded: the jitted advance_to
called again; jit included: one collimator.simulate call), PathSim, bdsim, and gflow with
each backend. Peers are run where installed (a scratch environment: docs/performance.md);
one that is not installed, or that has no such solver, is printed as such. Every runner's
y(2 s) is printed, so a fast wrong answer shows, and every time as a ratio to the hand-written
C loop of its case (the fastest honest baseline). Times are medians of --repeat rounds after
a warm call, one call of each runner a round, so that the runners of a case share the
machine's load (the slow peers: at most 3 rounds; (d): one tick of each in turn). The machine
is shared: read the ratios.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

import maglev_loop as M

TICK_S = 1e-3
ROW = "{case:5s} {who:44s} {t:>11s} {ratio:>9s} {y:>10s}  {note}"


class Table:
    """The rows of one run, each case's times as ratios to its first row (the hand-written C loop)."""

    def __init__(self):
        self.rows, self.base = [], {}
        self.best: dict[tuple[str, str], float] = {}  # (case, runner) -> the fastest round, where timed in rounds

    def add(self, case: str, who: str, t: float | None, y: float | None = None, note: str = "") -> None:
        if t is not None and case not in self.base:
            self.base[case] = t
        self.rows.append((case, who, t, y, note))

    def time_of(self, case: str, who: str, best: bool = False) -> float | None:
        if best:
            return self.best.get((case, who))
        return next((t for c, w, t, _, _ in self.rows if c == case and w == who), None)

    def print(self) -> None:
        print(ROW.format(case="case", who="runner", t="time", ratio="/ C loop", y="y(2 s)", note="notes"))
        for case, who, t, y, note in self.rows:
            ratio = "" if t is None else f"{t / self.base[case]:.2f}"
            print(ROW.format(case=case, who=who, t="-" if t is None else fmt_s(t), ratio=ratio,
                             y="-" if y is None else f"{y:.6f}", note=note))


def fmt_s(t: float) -> str:
    return f"{t * 1e6:.1f} us" if t < 1e-3 else f"{t * 1e3:.2f} ms" if t < 1.0 else f"{t:.2f} s"


# ---- gflow ---------------------------------------------------------------------------------
def gflow_model(**settings):
    import gflow
    return gflow.load(M.DIAGRAM, settings=dict(dict(output_step=M.DT_OUT), **settings))


RK4 = dict(solver="rk4", step=M.H)
RK45 = dict(solver="rk45", rtol=M.RTOL, atol=M.ATOL, max_step=M.STOP / 50)


def gflow_single(settings: dict, backend: str):
    """(runner of one gflow run with this backend, '') or (None, why the backend refuses it)."""
    from gflow.errors import GflowError
    model = gflow_model(**settings)

    def run():
        r = model.run(backend=backend)
        return float(r["beam.y"][-1]), r.stats

    try:
        _, stats = run()
    except GflowError as e:
        return None, str(e).splitlines()[0]
    if getattr(stats, "backend", backend) != backend:
        return None, f"it ran on the {stats.backend} backend"
    return run, ""


def gflow_sweep(kps: np.ndarray, backend: str):
    """(runner of gflow's batch of the kp variants with this backend (gflow.batch.run_variants, as
    `gflow sweep` runs them), '') or (None, why not). The runner gives (y(2 s) of each variant, how it ran)."""
    from gflow.batch import run_variants
    from gflow.errors import GflowError
    from gflow.targets import resolve_targets
    model = gflow_model(**RK4)
    targets = resolve_targets(model.checked, ["pid.kp"])
    variants = [(i, {"pid.kp": float(k)}) for i, k in enumerate(kps)]

    def run():
        old = os.environ.get("GFLOW_BACKEND")
        os.environ["GFLOW_BACKEND"] = backend  # a batch takes the default backend (gflow.native.segment)
        try:
            outcomes, reports = run_variants(model.checked, targets, variants, model.settings)
        finally:
            os.environ.pop("GFLOW_BACKEND")
            if old is not None:
                os.environ["GFLOW_BACKEND"] = old
        if any(o.result is None for o in outcomes):
            raise RuntimeError("variants failed: " + "; ".join(o.error for o in outcomes if o.result is None)[:300])
        ran = {getattr(o.result.stats, "backend", "python") for o in outcomes}
        how = ", ".join(f"{r.size} batched" if r.batched else f"{r.size} one by one ({r.why})" for r in reports)
        return np.array([float(o.result["beam.y"][-1]) for o in outcomes]), how, ran

    try:
        _, _, ran = run()
    except GflowError as e:
        return None, str(e).splitlines()[0]
    if ran != {backend}:
        return None, f"it ran on the {', '.join(sorted(ran))} backend"
    return run, ""


class GflowTicks:
    """The loop advanced 1 ms at a time with this backend, as the real-time runner does (gflow.hardware.realtime)."""

    def __init__(self, settings: dict, backend: str, ticks: int):
        from gflow.simulate import Simulation
        model = gflow_model(**dict(settings, output_step=TICK_S, stop=ticks * TICK_S))
        self.sim = Simulation(model.system, model.settings, backend=backend)  # GflowError: no such backend here
        with self.sim.numerics():
            self.sim.events()

    def tick(self, k: int) -> None:
        self.sim.advance_to(k * TICK_S)
        self.sim.events()

    def y(self) -> float:
        return float(self.sim.result()["beam.y"][-1])


class CTicks:
    """The hand-written C loop advanced 1 ms (10 RK4 steps) a call."""

    def __init__(self, dll):
        self.dll, self.x = dll, np.zeros(4)
        self.addr, self.per = self.x.ctypes.data, int(round(TICK_S / M.H))

    def tick(self, k: int) -> None:
        self.dll.rk4_advance(M.KP, self.addr, M.H, self.per)

    def y(self) -> float:
        return M.NUM * self.x[0]


class FloatTicks:
    """The hand loop of Python floats advanced 1 ms (10 RK4 steps) a call."""

    def __init__(self):
        self.x, self.per = (0.0, 0.0, 0.0, 0.0), int(round(TICK_S / M.H))

    def tick(self, k: int) -> None:
        self.x = M.float_rk4_steps(self.x, self.per)

    def y(self) -> float:
        return M.NUM * self.x[0]


# ---- the cases -------------------------------------------------------------------------------
def add_timed(tab: Table, case: str, contenders: list, rounds: int) -> None:
    """Time the contenders (who, runner or None, note or why not, result -> (y, note)) in rounds, one call of
    each a round (so that they share the machine's load), after a warm call; a row each, median time."""
    live = [(who, fn, note, read) for who, fn, note, read in contenders if fn is not None]
    times = {who: [] for who, _, _, _ in live}
    last = {who: fn() for who, fn, _, _ in live}
    for _ in range(rounds):
        for who, fn, _, _ in live:
            t0 = time.perf_counter()
            last[who] = fn()
            times[who].append(time.perf_counter() - t0)
    for who, fn, note, read in contenders:
        if fn is None:
            tab.add(case, who, None, note=note)
            continue
        y, more = read(last[who])
        tab.add(case, who, statistics.median(times[who]), y, "; ".join(x for x in (more, note) if x))
        tab.best[(case, who)] = min(times[who])


def plain(out):
    return out, ""


def with_stats(out):
    y, st = out
    return y, f"{st.steps} steps" + (f", {st.rejected} rejected" if st.rejected else "")


def gflow_contenders(settings: dict) -> list:
    out = []
    for backend in ("c", "python"):
        run, why = gflow_single(settings, backend)
        out.append((f"gflow, {backend} backend", run, f"not available: {why}" if run is None else "", with_stats))
    return out


def case_a(tab: Table, dll, r: int, slow: int, skip_slow: bool) -> None:
    n, every = int(round(M.STOP / M.H)), int(round(M.DT_OUT / M.H))
    ylog = np.zeros(n // every + 1)
    fast = None if dll is None else M.c_loop("-O3 -march=native")
    no_c = M.missing.get("hand-written C", "")
    contenders = [
        ("hand-written C (cc -O2, ctypes)", dll and (lambda: dll.rk4_run(M.KP, M.H, n, every, ylog.ctypes.data)),
         no_c, plain),
        ("hand-written C (cc -O3 -march=native)",
         fast and (lambda: fast.rk4_run(M.KP, M.H, n, every, ylog.ctypes.data)),
         no_c, plain),
        *gflow_contenders(RK4),
        ("hand loop, Python floats", M.hand_rk4_floats, "", plain),
        ("hand loop, numpy arrays", M.hand_rk4, "", plain),
    ]
    add_timed(tab, "(a)", contenders, r)
    ps = None if skip_slow else M.pathsim_runner("RK4")
    add_timed(tab, "(a)", [("PathSim RK4", ps, "--skip-slow" if skip_slow else
                            M.version("pathsim") if ps else M.missing["pathsim"], plain)], slow)
    tab.add("(a)", "pycollimator", None, note="no fixed-step RK4 in its JAX backend (dopri5, bdf)")
    tab.add("(a)", "bdsim, solve_ivp", None, note="no fixed-step RK4 (solve_ivp's methods)")


def case_b(tab: Table, dll, r: int, slow: int, skip_slow: bool, coll) -> None:
    ylog, counts = np.zeros(int(round(M.STOP / M.DT_OUT)) + 1), np.zeros(2, dtype=np.int64)

    def c_rk45():
        y = dll.rk45_run(M.KP, M.STOP, M.RTOL, M.ATOL, M.STOP / 50, M.DT_OUT, ylog.ctypes.data, counts.ctypes.data)
        return y, f"{counts[0]} steps, {counts[1]} rejected"

    contenders = [
        ("hand-written C Dormand-Prince", dll and c_rk45, M.missing.get("hand-written C", ""), lambda o: o),
        *gflow_contenders(RK45),
        ("solve_ivp RK45, hand-written rhs", M.hand_solve_ivp, "", lambda o: (o[0], f"{o[1].nfev} evaluations")),
        ("pycollimator dopri5, jit excluded", coll and coll[0],
         coll[2] if coll else M.missing["pycollimator"], plain),
    ]
    add_timed(tab, "(b)", contenders, r)
    if coll is not None:  # it compiles at every call: one call, timed alone
        t0 = time.perf_counter()
        y = coll[1]()
        tab.add("(b)", "pycollimator dopri5, jit included", time.perf_counter() - t0, y, "one run")
    bd = None if skip_slow else M.bdsim_runner()
    ps = None if skip_slow else M.pathsim_runner("RKDP54")
    why = {k: "--skip-slow" if skip_slow else M.missing.get(k, M.version(k)) for k in ("bdsim", "pathsim")}
    add_timed(tab, "(b)", [("bdsim RK45 (solve_ivp)", bd, why["bdsim"], plain),
                           ("PathSim RKDP54", ps, why["pathsim"], plain)], slow)


def case_c(tab: Table, dll, m: int, r: int) -> None:
    kps = np.linspace(2.0, 10.0, m)
    n, every, mid = int(round(M.STOP / M.H)), int(round(M.DT_OUT / M.H)), m // 2
    ylogs, yend = np.zeros((m, n // every + 1)), np.zeros(m)

    def c_sweep():
        dll.rk4_sweep(kps.ctypes.data, m, M.H, n, every, ylogs.ctypes.data, yend.ctypes.data)
        return yend.copy()

    def read_gflow(out):
        ys, how, _ = out
        diff = "" if dll is None else f"; max |y(2 s) - C's| over the variants {np.max(np.abs(ys - yend)):.1e}"
        return float(ys[mid]), how + diff

    contenders = [(f"hand-written C, {m} runs one after another", dll and c_sweep, M.missing.get("hand-written C", ""),
                   lambda ys: (float(ys[mid]), f"y(2 s) of variant {mid} (kp {kps[mid]:.4g})"))]
    for backend in ("c", "python"):
        run, why = gflow_sweep(kps, backend)
        contenders.append((f"gflow batch, {backend} backend", run, f"not available: {why}" if run is None else "",
                           read_gflow))
    add_timed(tab, "(c)", contenders, max(1, min(r, 3)))
    pick = sorted({0, m // 4, mid, 3 * m // 4, m - 1})
    t0 = time.perf_counter()
    ys = [M.hand_rk4_floats(kps[i]) for i in pick]
    t = (time.perf_counter() - t0) * m / len(pick)
    tab.add("(c)", f"hand loop, Python floats, {m} one after another", t, ys[pick.index(mid)],
            f"extrapolated from {len(pick)} variants")
    t_a = tab.time_of("(a)", "PathSim RK4")
    tab.add("(c)", "PathSim RK4", None if t_a is None else t_a * m, None,
            "no batch: (a)'s time x variants" if t_a is not None else "no batch, and (a) did not run it")
    tab.add("(c)", "pycollimator, bdsim", None, note="no fixed-step RK4 (see (a))")


def case_d(tab: Table, dll, ticks: int) -> None:
    """Every contender advanced tick by tick, one tick of each in turn (so that they share the load)."""
    from gflow.errors import GflowError
    contenders = [("hand-written C, 10 RK4 steps a call", CTicks(dll) if dll else None,
                    M.missing.get("hand-written C", ""))]
    for label, settings in (("rk4 1e-4 s", RK4), ("rk23 rtol 1e-6 (the diagram's)", {})):
        for backend in ("c", "python"):
            try:
                contenders.append((f"gflow {label}, {backend} backend", GflowTicks(settings, backend, ticks),
                                   "target < 50 us" if backend == "c" else ""))
            except GflowError as e:
                contenders.append((f"gflow {label}, {backend} backend", None, f"not available: {e}"))
    contenders.append(("hand loop, Python floats, 10 RK4 steps", FloatTicks(), ""))
    from gflow.simulate import Simulation
    live = [(who, c) for who, c, _ in contenders if c is not None]
    times = {who: [] for who, _ in live}
    with Simulation.numerics():  # as the runner: overflow and 0/0 are found by the loop's checks
        for k in range(1, ticks + 1):
            for who, c in live:
                t0 = time.perf_counter()
                c.tick(k)
                times[who].append(time.perf_counter() - t0)
    for who, c, note in contenders:
        tab.add("(d)", who, None if c is None else statistics.median(times[who]), None if c is None else c.y(), note)


def case_e(repeat: int) -> list[str]:
    """Whole processes, bytecode cached (maglev_loop.bytecode_env), one of each in turn: numpy's import,
    gflow run with each backend; then first runs with an empty C cache against cached ones. Wall time,
    and the CPU time of the process and its children (what the machine's load moves least)."""
    run = [sys.executable, "-m", "gflow.cli", "run", M.DIAGRAM, "--quiet", "--backend"]
    cmds = {"python -c 'import numpy'": [sys.executable, "-c", "import numpy"],
            **{f"gflow run maglev_pid.yaml --backend {b}": run + [b] for b in ("auto", "c", "python")}}
    env = M.bytecode_env()
    got = {who: [] for who in cmds}
    for who, cmd in cmds.items():
        _timed(cmd, env)  # warm: the bytecode, the C cache
    for _ in range(repeat):
        for who, cmd in cmds.items():
            got[who].append(_timed(cmd, env))
    if any(None in v for v in got.values()):
        return [f"(e) failed: {', '.join(who for who, v in got.items() if None in v)}"]
    med = {who: (statistics.median(w for w, _ in v), statistics.median(c for _, c in v)) for who, v in got.items()}
    numpy_s = med["python -c 'import numpy'"]
    lines = [f"(e) start-up, median of {repeat} processes each, in turn, bytecode cached (wall / CPU):",
             f"    python -c 'import numpy': {numpy_s[0]:.3f} s / {numpy_s[1]:.3f} s"]
    for who in list(cmds)[1:]:
        w, c = med[who]
        lines.append(f"    {who}: {w:.3f} s / {c:.3f} s = {w / numpy_s[0]:.2f} / {c / numpy_s[1]:.2f} x numpy's import"
                     + ("   (target <= 2)" if "auto" in who else ""))
    firsts, cached = [], []
    for _ in range(repeat):
        with tempfile.TemporaryDirectory() as cache:
            env = M.bytecode_env(GFLOW_CACHE_DIR=cache)
            firsts.append(_timed(run + ["c"], env))
            cached.append(_timed(run + ["c"], env))
    if None not in firsts + cached:
        (fw, fc), (cw, cc) = [(statistics.median(w for w, _ in v), statistics.median(c for _, c in v))
                              for v in (firsts, cached)]
        lines.append(f"    --backend c with an empty C cache {fw:.3f} s / {fc:.3f} s, "
                     f"then cached {cw:.3f} s / {cc:.3f} s: "
                     f"+{fw - cw:.3f} s / +{fc - cc:.3f} s to compile   (target < 0.5 s)")
    return lines


def _timed(cmd, env) -> tuple[float, float] | None:
    """(wall s, CPU s of the process and its children) of running cmd, or None when it fails."""
    r0, t0 = resource.getrusage(resource.RUSAGE_CHILDREN), time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, env=env)
    wall, r1 = time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return (wall, cpu) if done.returncode == 0 else None


def machine() -> str:
    load = os.getloadavg() if hasattr(os, "getloadavg") else ("?",) * 3
    cc = M.c_compiler() or "no C compiler"
    return (f"{platform.machine()}, {os.cpu_count()} cores, load {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; "
            f"Python {platform.python_version()}, numpy {np.__version__}; C: {cc}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--variants", type=int, default=1000, help="(c)'s variants")
    ap.add_argument("--ticks", type=int, default=2000, help="(d)'s 1 ms ticks")
    ap.add_argument("--skip-slow", action="store_true", help="leave out PathSim and bdsim (seconds a run)")
    ap.add_argument("--no-startup", action="store_true", help="leave out (e)")
    args = ap.parse_args(argv)
    r, slow = args.repeat, max(1, min(args.repeat, 3))
    print(f"maglev PID loop, 0..{M.STOP:g} s; median of {r} warm runs (PathSim, bdsim: {slow})")
    print(f"machine: {machine()}\n")
    dll = M.c_loop()
    coll = M.collimator_runners()
    tab = Table()
    case_a(tab, dll, r, slow, args.skip_slow)
    case_b(tab, dll, r, slow, args.skip_slow, coll)
    case_c(tab, dll, args.variants, r)
    case_d(tab, dll, args.ticks)
    tab.print()
    print()
    summary(tab)
    if not args.no_startup:
        print("\n".join(case_e(max(3, min(r, 7)))))
    print(f"\nmachine at the end: {machine()}")
    return 0


def summary(tab: Table) -> None:
    """The issue's targets as ratios of this run: of the medians, and of the fastest rounds (what the
    machine's load moves least)."""
    def ratio(case, a, b, text):
        ta, tb = tab.time_of(case, a), tab.time_of(case, b)
        ba, bb = tab.time_of(case, a, best=True), tab.time_of(case, b, best=True)
        print(f"{case} {text}: " + ("-" if ta is None or tb is None else f"{ta / tb:.2f}")
              + ("" if ba is None or bb is None else f"   (fastest rounds: {ba / bb:.2f})"))

    ratio("(a)", "gflow, c backend", "hand-written C (cc -O2, ctypes)", "gflow C / hand-written C (target <= 2)")
    ratio("(a)", "gflow, python backend", "gflow, c backend", "gflow Python / gflow C (target ~50)")
    ratio("(a)", "gflow, python backend", "hand loop, Python floats", "gflow Python / Python floats")
    ratio("(b)", "pycollimator dopri5, jit excluded", "gflow, c backend", "pycollimator jitted / gflow C (target >= 5)")
    ratio("(b)", "solve_ivp RK45, hand-written rhs", "gflow, c backend", "solve_ivp / gflow C (target >= 10)")
    c_rows = [w for c, w, _, _, _ in tab.rows if c == "(c)"]
    ratio("(c)", "gflow batch, c backend", c_rows[0], "gflow batch C / C loop over the variants (target <= 1.5)")
    ratio("(c)", "gflow batch, python backend", "gflow batch, c backend", "gflow batch Python / gflow batch C")
    t = tab.time_of("(d)", "gflow rk4 1e-4 s, c backend")
    print("(d) a 1 ms tick, gflow C: " + ("-" if t is None else f"{t * 1e6:.1f} us (target < 50 us)"))


if __name__ == "__main__":
    sys.exit(main())
