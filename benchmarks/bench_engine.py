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
import sys
import time

import numpy as np

from maglev_loop import (ATOL, DIAGRAM, DT_OUT, H, HERE, NUM, RTOL, STOP, bdsim_runner, hand_rk4,
                         hand_rk4_floats, hand_solve_ivp, median_time, pathsim_runner, startup_time)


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
    """gflow's Python engine (backend python: the figures of this script and bench_instructions.py stay
    comparable across commits; bench_native.py compares the C backend)."""
    import gflow
    if solver == "rk4":
        model = gflow.load(DIAGRAM, settings=dict(solver="rk4", step=H, output_step=DT_OUT))
    else:
        model = gflow.load(DIAGRAM, settings=dict(solver=solver, rtol=rtol, atol=atol, output_step=DT_OUT,
                                                  max_step=STOP / 50))

    def run():
        r = model.run(backend="python")
        run.trace = r["beam.y"]  # type: ignore[attr-defined]  # the last run's, for the accuracy column
        return float(r["beam.y"][-1]), r.stats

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
    sim = Simulation(m.system, m.settings, backend="python")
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
    print(f"(a) gflow / hand-written numpy RK4 = {t_g4 / t_h4:.2f}   (numpy arrays of 4: a slow baseline)")
    print(f"(a) gflow / hand-written float RK4 = {t_g4 / t_f4:.2f}   (the honest pure-Python baseline; C: bench_native.py)")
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
