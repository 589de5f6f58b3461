"""Simulation speed of the maglev PID loop: gflow against hand-written numpy, solve_ivp and the peers.

    python benchmarks/bench_engine.py [--repeat 5]

The loop of diagrams/maglev_pid.yaml (step -> sum -> PID with derivative filter -> +-12 V
saturation -> beam 337.5/(s^2+8.1s+5994), unity feedback), 0..2 s, logged every 1 ms:
  (a) rk4 at a fixed 1e-4 s step (20,000 steps)
  (b) rk45 at rtol 1e-6, atol 1e-9
  (c) the stiff solver rosenbrock23 at (b)'s rtol 1e-6, atol 1e-9
  (d) rosenbrock23 and rk23 at the default rtol 1e-3, atol 1e-6
  (e) what the real-time runner integrates a 10 ms tick: diagrams/maglev_pid_rig.yaml's twin
      with the paper's continuous PID (the filter kicked by every 10 ms sample), advanced
      tick by tick as gflow.hardware.realtime does (no board, no pacing): median time and steps a tick
Each is timed warm, median of --repeat runs, next to, in the same process:
  - a hand-written numpy RK4 loop of the same closed loop,
  - scipy's solve_ivp RK45 on a hand-written right-hand side,
  - (c), (d): solve_ivp's implicit Radau and BDF on that right-hand side, at the same tolerances
    (their Jacobian by finite differences, as gflow's),
  - bdsim and PathSim on the same diagram, when installed (`pip install -e '.[bench]'`).
The machine is shared and noisy: read the ratios, not the absolute times. Every result's
final value is printed too, so a fast wrong answer shows.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
DIAGRAM = os.path.join(HERE, "..", "diagrams", "maglev_pid.yaml")
STOP, H, DT_OUT = 2.0, 1e-4, 1e-3
RTOL, ATOL = 1e-6, 1e-9
KP, KI, KD, N = 6.55, 149.36, 0.022, 1.0e4
NUM, DEN = 337.5, (1.0, 8.1, 5994.0)
VMAX = 12.0


def median_time(fn, repeat: int):
    fn()  # warm
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


# ---- the closed loop written by hand ------------------------------------------------------
def f_hand(t, x):
    """States: beam (x0, x1: controllable form), PID integral of e (x2), derivative filter (x3)."""
    y = NUM * x[0]
    e = 1.0 - y
    u = KP * e + KI * x[2] + KD * N * (e - x[3])
    u = min(max(u, -VMAX), VMAX)
    return np.array([x[1], u - DEN[2] * x[0] - DEN[1] * x[1], e, N * (e - x[3])])


def hand_rk4():
    x = np.zeros(4)
    n = int(round(STOP / H))
    every = int(round(DT_OUT / H))
    ys = [0.0]
    t = 0.0
    for k in range(n):
        k1 = f_hand(t, x)
        k2 = f_hand(t + H / 2, x + H / 2 * k1)
        k3 = f_hand(t + H / 2, x + H / 2 * k2)
        k4 = f_hand(t + H, x + H * k3)
        x = x + H / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t = (k + 1) * H
        if (k + 1) % every == 0:
            ys.append(NUM * x[0])
    return ys[-1]


def hand_rk4_floats():
    """The same RK4 loop on Python floats, no arrays: the fastest pure-Python baseline."""
    x0 = x1 = x2 = x3 = 0.0
    n = int(round(STOP / H))
    every = int(round(DT_OUT / H))
    h2, h6 = H / 2, H / 6
    a1, a2, kdn = DEN[1], DEN[2], KD * N

    def f(x0, x1, x2, x3):
        e = 1.0 - NUM * x0
        u = KP * e + KI * x2 + kdn * (e - x3)
        u = -VMAX if u < -VMAX else VMAX if u > VMAX else u
        return x1, u - a2 * x0 - a1 * x1, e, N * (e - x3)

    y = 0.0
    for k in range(n):
        p0, p1, p2, p3 = f(x0, x1, x2, x3)
        q0, q1, q2, q3 = f(x0 + h2 * p0, x1 + h2 * p1, x2 + h2 * p2, x3 + h2 * p3)
        r0, r1, r2, r3 = f(x0 + h2 * q0, x1 + h2 * q1, x2 + h2 * q2, x3 + h2 * q3)
        s0, s1, s2, s3 = f(x0 + H * r0, x1 + H * r1, x2 + H * r2, x3 + H * r3)
        x0 += h6 * (p0 + 2 * q0 + 2 * r0 + s0)
        x1 += h6 * (p1 + 2 * q1 + 2 * r1 + s1)
        x2 += h6 * (p2 + 2 * q2 + 2 * r2 + s2)
        x3 += h6 * (p3 + 2 * q3 + 2 * r3 + s3)
        if (k + 1) % every == 0:
            y = NUM * x0
    return y


def hand_solve_ivp(method: str = "RK45", rtol: float = RTOL, atol: float = ATOL):
    from scipy.integrate import solve_ivp
    t_eval = np.linspace(0.0, STOP, int(round(STOP / DT_OUT)) + 1)
    sol = solve_ivp(f_hand, (0.0, STOP), np.zeros(4), method=method, rtol=rtol, atol=atol, t_eval=t_eval)
    return NUM * sol.y[0, -1], sol


def solve_ivp_runner(method: str, rtol: float, atol: float):
    def run():
        y, sol = hand_solve_ivp(method, rtol, atol)
        run.trace = NUM * sol.y[0]  # type: ignore[attr-defined]
        return y, f"{sol.nfev} evaluations, {sol.njev} Jacobians, {sol.nlu} LU"
    return run


def reference_trace():
    """beam.y on the logging grid from Radau at rtol 1e-10: what the stiff cases' accuracy is measured against."""
    return hand_solve_ivp("Radau", 1e-10, 1e-13)[1].y[0] * NUM


# ---- gflow ---------------------------------------------------------------------------------
def gflow_runner(solver: str, rtol: float = RTOL, atol: float = ATOL):
    import gflow
    if solver == "rk4":
        model = gflow.load(DIAGRAM, settings=dict(solver="rk4", step=H, output_step=DT_OUT))
    else:
        model = gflow.load(DIAGRAM, settings=dict(solver=solver, rtol=rtol, atol=atol, output_step=DT_OUT,
                                                  max_step=STOP / 50))

    def run():
        r = model.run()
        run.trace = r["beam.y"]  # type: ignore[attr-defined]  # the last run's, for the accuracy column
        return float(r["beam.y"][-1]), r.stats

    return run


# ---- peers -----------------------------------------------------------------------------------
def pid_tf():
    """kp + ki/s + kd n s/(s + n) as one transfer function (num, den), for peers' LTI blocks."""
    num = [KP + KD * N, KP * N + KI, KI * N]
    den = [1.0, N, 0.0]
    return num, den


def bdsim_runner():
    try:
        import bdsim
    except ImportError:
        return None
    num, den = pid_tf()

    def run_wired():
        import contextlib
        import io
        sim = bdsim.BDSim(animation=False, graphics=False, progress=False)
        bd = sim.blockdiagram()
        ref = bd.STEP(T=0.0)
        err = bd.SUM("+-")
        pid = bd.LTI_SISO(num, den)
        sat = bd.CLIP(min=-VMAX, max=VMAX)
        beam = bd.LTI_SISO([NUM], list(DEN))
        bd.connect(ref, err[0])
        bd.connect(beam, err[1])
        bd.connect(err, pid)
        bd.connect(pid, sat)
        bd.connect(sat, beam)
        with contextlib.redirect_stdout(io.StringIO()):
            bd.compile()
            out = sim.run(bd, T=STOP, dt=DT_OUT, solver="RK45", solver_args=dict(rtol=RTOL, atol=ATOL),
                          watch=[beam])
        return float(np.ravel(out.y0)[-1])

    return run_wired


def pathsim_runner():
    try:
        from pathsim import Connection, Simulation
        from pathsim.blocks import Adder, Function, Scope, StepSource, TransferFunctionNumDen
        from pathsim.solvers import RK4
    except ImportError:
        return None
    num, den = pid_tf()

    def run():
        ref = StepSource(amplitude=1.0, tau=0.0)
        err = Adder("+-")
        pid = TransferFunctionNumDen(Num=num, Den=den)
        sat = Function(lambda u: min(max(u, -VMAX), VMAX))
        beam = TransferFunctionNumDen(Num=[NUM], Den=list(DEN))
        sco = Scope(sampling_period=DT_OUT)
        blocks = [ref, err, pid, sat, beam, sco]
        conns = [Connection(ref, err[0]), Connection(beam, err[1], sco), Connection(err, pid),
                 Connection(pid, sat), Connection(sat, beam)]
        sim = Simulation(blocks, conns, dt=H, Solver=RK4, log=False)
        sim.run(STOP, adaptive=False)
        t, data = sco.read()
        return float(np.ravel(data[0])[-1])

    return run


def tick_costs(solver: str, rtol: float, atol: float, ticks: int = 200, tick_s: float = 0.01):
    """(median s, median trial steps) a tick of the rig twin with a continuous PID, advanced as the runner does."""
    import tempfile

    import gflow
    from gflow.simulate import Simulation
    rig = os.path.join(HERE, "..", "diagrams", "maglev_pid_rig.yaml")
    text = open(rig).read().replace("sample_time: 0.01, lower:", "n: 10000, lower:")  # the paper's PID
    text = text.replace("diagram: parts/", "diagram: " + os.path.join(os.path.dirname(rig), "parts") + "/")
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "rig_continuous_pid.yaml")
        with open(path, "w") as f:
            f.write(text)
        m = gflow.load(path, settings=dict(solver=solver, rtol=rtol, atol=atol, max_step=1e-3, output_step=tick_s))
    sim = Simulation(m.system, m.settings)
    times, steps = [], []
    with sim.numerics():
        sim.events()
        for k in range(1, ticks + 1):
            n0 = sim.stats.steps + sim.stats.rejected
            t0 = time.perf_counter()
            sim.advance_to(k * tick_s)
            sim.events()
            times.append(time.perf_counter() - t0)
            steps.append(sim.stats.steps + sim.stats.rejected - n0)
    return statistics.median(times), statistics.median(steps)


def startup_time(repeat: int) -> float:
    """A whole `gflow run diagrams/maglev_pid.yaml` process, median wall time."""
    cmd = [sys.executable, "-m", "gflow.cli", "run", DIAGRAM, "--quiet"]
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    r = args.repeat
    print(f"maglev PID loop, 0..{STOP:g} s, log every {DT_OUT:g} s; median of {r} warm runs\n")

    rows = []
    t_g4, (y_g4, st4) = median_time(gflow_runner("rk4"), r)
    t_h4, y_h4 = median_time(hand_rk4, r)
    rows.append(("(a) rk4, h = 1e-4 s", "gflow", t_g4, y_g4, f"{st4.steps} steps"))
    rows.append(("", "hand-written numpy RK4", t_h4, y_h4, ""))
    t_f4, y_f4 = median_time(hand_rk4_floats, r)
    rows.append(("", "hand-written RK4 on Python floats", t_f4, y_f4, ""))
    ps = pathsim_runner()
    if ps is not None:
        t_p4, y_p4 = median_time(ps, max(1, min(r, 3)))
        rows.append(("", "PathSim RK4", t_p4, y_p4, ""))
    t_g45, (y_g45, st45) = median_time(gflow_runner("rk45"), r)
    t_s45, (y_s45, _) = median_time(hand_solve_ivp, r)
    rows.append(("(b) rk45, rtol 1e-6, atol 1e-9", "gflow", t_g45, y_g45,
                 f"{st45.steps} steps, {st45.rejected} rejected"))
    rows.append(("", "solve_ivp RK45, hand-written rhs", t_s45, y_s45, ""))
    bs = bdsim_runner()
    if bs is not None:
        t_b45, y_b45 = median_time(bs, max(1, min(r, 3)))
        rows.append(("", "bdsim RK45 (solve_ivp)", t_b45, y_b45, ""))

    stiff = {}
    ref = reference_trace()

    def err(runner) -> str:
        return f"max |error| {np.max(np.abs(runner.trace - ref)):.1e} mm; "

    for case, (rt, at, label) in (("(c)", (RTOL, ATOL, "1e-6, atol 1e-9")), ("(d)", (1e-3, 1e-6, "1e-3, atol 1e-6"))):
        g = gflow_runner("rosenbrock23", rt, at)
        t_r, (y_r, st_r) = median_time(g, r)
        rows.append((f"{case} stiff, rtol {label}", "gflow rosenbrock23", t_r, y_r,
                     err(g) + f"{st_r.steps} steps, {st_r.rejected} rejected, {st_r.nfev} evaluations"))
        times = {"gflow": t_r}
        if case == "(d)":
            g = gflow_runner("rk23", rt, at)
            t_e, (y_e, st_e) = median_time(g, r)
            rows.append(("", "gflow rk23", t_e, y_e, err(g) + f"{st_e.steps} steps, {st_e.rejected} rejected"))
            times["rk23"] = t_e
        for method in ("Radau", "BDF"):
            m = solve_ivp_runner(method, rt, at)
            t_m, (y_m, note) = median_time(m, r)
            rows.append(("", f"solve_ivp {method}, hand-written rhs", t_m, y_m, err(m) + note))
            times[method] = t_m
        stiff[case] = times

    print(f"{'case':32s} {'runner':34s} {'time':>9s} {'y(2 s)':>10s}  notes")
    for case, who, t, y, note in rows:
        print(f"{case:32s} {who:34s} {t:8.3f}s {y:10.6f}  {note}")
    print()
    print(f"(a) gflow / hand-written numpy RK4 = {t_g4 / t_h4:.2f}   (target <= 2)")
    print(f"(a) gflow / hand-written float RK4 = {t_g4 / t_f4:.2f}   (the fastest pure-Python loop)")
    if ps is not None:
        print(f"(a) PathSim / gflow                = {t_p4 / t_g4:.2f}")
    print(f"(b) gflow / solve_ivp RK45         = {t_g45 / t_s45:.2f}   (target <= 2)")
    if bs is not None:
        print(f"(b) bdsim / gflow                  = {t_b45 / t_g45:.2f}")
    for case, times in stiff.items():
        print(f"{case} solve_ivp Radau / gflow rosenbrock23 = {times['Radau'] / times['gflow']:.2f}   "
              f"BDF / rosenbrock23 = {times['BDF'] / times['gflow']:.2f}"
              + (f"   gflow rk23 / rosenbrock23 = {times['rk23'] / times['gflow']:.2f}" if "rk23" in times else ""))
    print("\n(e) a 10 ms tick of the rig twin with the paper's continuous PID (max_step 1 ms), median of 200:")
    for rt, at in ((1e-6, 1e-9), (1e-3, 1e-6)):
        costs = {solver: tick_costs(solver, rt, at) for solver in ("rk23", "rosenbrock23")}
        print(f"    rtol {rt:g}, atol {at:g}: " + "; ".join(f"{solver} {c[0] * 1e3:.2f} ms, {c[1]:g} steps"
                                                         for solver, c in costs.items())
              + f"; rk23 / rosenbrock23 = {costs['rk23'][0] / costs['rosenbrock23'][0]:.2f}")
    ts = startup_time(max(3, min(r, 5)))
    print(f"whole process `gflow run diagrams/maglev_pid.yaml`: {ts:.2f} s (target < 1 s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
