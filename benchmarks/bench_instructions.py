"""bench_engine's (a) and (b) counted in CPU instructions (valgrind's callgrind), not timed.

    python benchmarks/bench_instructions.py [--runs 1]

On a shared machine timings drift by 30 % from one minute to the next (docs/performance.md);
an instruction count is the same for the same program and input whatever else the machine
does. Each contender runs in its own process under `valgrind --tool=callgrind`, once warm
(loading, compiling, numpy's first calls), then --runs more times; the same process with 0
more runs is counted too, and the difference divided by --runs is one run's cost. The
contenders are bench_engine's, on the same maglev PID loop with the +-12 V limit, 0..2 s:
  (a) gflow rk4 at 1e-4 s (20,000 steps) against the hand-written numpy RK4 loop;
  (b) gflow rk45 at rtol 1e-6, atol 1e-9 against scipy's solve_ivp RK45 on the hand-written
      right-hand side.
Instructions are not time (cache misses and memory stalls are not in them), but for these
interpreter-bound loops the ratios agree with the timed ones of quiet runs. Takes about
7 minutes on this machine: the programs run some 50 times slower under valgrind.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
CONTENDERS = {
    "gflow rk4": "gflow_runner('rk4')",
    "numpy rk4 (hand-written)": "lambda: hand_rk4()",
    "gflow rk45": "gflow_runner('rk45')",
    "solve_ivp RK45 (hand-written rhs)": "solve_ivp_runner('RK45', RTOL, ATOL)",
}
PAIRS = (("(a)", "gflow rk4", "numpy rk4 (hand-written)", 2.0),
         ("(b)", "gflow rk45", "solve_ivp RK45 (hand-written rhs)", 2.0))


def child(name: str, runs: int) -> None:
    sys.path.insert(0, HERE)
    import bench_engine as b
    run = eval(CONTENDERS[name], vars(b))  # noqa: S307 - our own table of constructors, above
    run()  # warm
    for _ in range(runs):
        run()


def instructions(name: str, runs: int) -> int:
    """Instructions of one child process that runs `name` warm, then `runs` more times."""
    python = os.path.realpath(sys.executable)  # not a shim script: valgrind must count python itself
    cmd = ["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null", python, __file__,
           "--child", name, "--runs", str(runs)]
    done = subprocess.run(cmd, capture_output=True, text=True)
    m = re.search(r"Collected : (\d+)", done.stderr)
    if done.returncode != 0 or not m:
        raise SystemExit(f"{name}: valgrind failed:\n{done.stderr[-2000:]}")
    return int(m.group(1))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1, help="runs counted after the warm one")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        child(args.child, args.runs)
        return 0
    if shutil.which("valgrind") is None:
        print("valgrind is not installed (Debian: apt-get install valgrind)")
        return 1
    print(f"instructions a run (callgrind, {args.runs} run(s) after a warm one, minus the same process without them)")
    per_run = {}
    for name in CONTENDERS:
        n = (instructions(name, args.runs) - instructions(name, 0)) / args.runs
        per_run[name] = n
        print(f"  {name:36s} {n / 1e6:10.1f} million")
    for tag, ours, theirs, target in PAIRS:
        print(f"{tag} {ours} / {theirs} = {per_run[ours] / per_run[theirs]:.2f}   (target <= {target:g}, in time)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
