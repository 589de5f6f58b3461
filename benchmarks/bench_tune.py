"""Tuning speed: `gflow tune` with batched rounds vs the Nelder-Mead tuner it replaced, end to end, same tree.

    python benchmarks/bench_tune.py [--repeat 2] [--all] [--alone]

Each case is run as its own process, as a user runs it (imports, loading, the search, the
verification, the small-signal margins), and timed from outside:
  after:  gflow tune DIAGRAM --block pid --output SIGNAL [--set ...]  (this tree's gflow.tuning);
  before: the same through the Nelder-Mead tuner of commit BEFORE (gflow/tuning.py as it was
          there, read with `git show`, run with this tree's engine: 60 simulations one at a time).
The two alternate --repeat times and the fastest of each is kept (the machine has 2 cores and
is shared: read the ratios). Printed per case: both times, the ratio, the search's own time
(wall_s) and both tuned costs (the verified error integral, lower is better) with the overshoot
and, with a phase-margin bound, the tuned phase margin. --alone also times the new search with
every candidate run alone (--no-batch), which shows what the batching itself buys.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.join(HERE, "..")
BEFORE = "4a674e2"  # the last commit with the Nelder-Mead tuner
CASES = {
    "maglev 0.5": ("diagrams/maglev_pid.yaml", "beam.y", ["--set", "ref.final=0.5"]),
    "maglev 0.5, pm >= 45": ("diagrams/maglev_pid.yaml", "beam.y", ["--set", "ref.final=0.5",
                                                                   "--min-phase-margin", "45"]),
    "maglev 1.0 (pinned)": ("diagrams/maglev_pid.yaml", "beam.y", []),
    "maglev unlimited": ("diagrams/maglev_pid_unlimited.yaml", "beam.y", []),
    "maglev hall": ("diagrams/maglev_hall.yaml", "calib.y", []),
    "motor (sampled PI)": ("diagrams/discrete_pid_motor.yaml", "motor.y", []),
    "multirate": ("diagrams/multirate.yaml", "plant.y", ["--block", "ctrl"]),
}
DEFAULT_CASES = ("maglev 0.5", "maglev 0.5, pm >= 45")

# runs one tune in a fresh process and prints its result as JSON (module: this tree's or the old one)
RUNNER = r"""
import importlib.util, json, sys, time
t0 = time.perf_counter()
sys.path.insert(0, {root!r})
from gflow import api
from gflow.commands.common import parse_sets
path, output, block, sets, pm, module, batch = {args!r}
if module:
    spec = importlib.util.spec_from_file_location("gflow._tuning_before", module)
    tuning = importlib.util.module_from_spec(spec)
    sys.modules["gflow._tuning_before"] = tuning
    spec.loader.exec_module(tuning)
else:
    from gflow import tuning
model = api.load(path, set=parse_sets(sets))
kw = dict(min_phase_margin=pm) if pm is not None else {{}}
if not module and not batch:
    kw["batch"] = False
res = tuning.tune(model, block, output, **kw)
text = tuning.format_result(res, path)
v = res.verified
print(json.dumps(dict(wall=res.wall_s, total=time.perf_counter() - t0, evals=res.evaluations,
                      cost=v.error_integral, objective=v.objective, overshoot=v.metrics.overshoot,
                      feasible=v.feasible, pm=res.tuned_margins[0] if res.tuned_margins else None,
                      set_line=text.splitlines()[-1])))
"""


def run_case(path, output, extra, module=None, batch=True) -> dict:
    block, sets, pm = "pid", [], None
    it = iter(extra)
    for a in it:
        if a == "--set":
            sets.append(next(it))
        elif a == "--block":
            block = next(it)
        elif a == "--min-phase-margin":
            pm = float(next(it))
    code = RUNNER.format(root=ROOT, args=(os.path.join(ROOT, path), output, block, sets, pm, module, batch))
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    elapsed = time.perf_counter() - t0
    if out.returncode != 0:
        raise SystemExit(f"tune failed:\n{out.stderr}")
    r = json.loads(out.stdout.strip().splitlines()[-1])
    r["elapsed"] = elapsed
    return r


def before_module(tmp: str) -> str | None:
    try:
        src = subprocess.run(["git", "show", f"{BEFORE}:gflow/tuning.py"], capture_output=True, text=True,
                             cwd=ROOT, check=True).stdout
    except (OSError, subprocess.CalledProcessError) as e:
        print(f"(no 'before': cannot read gflow/tuning.py at {BEFORE}: {e})")
        return None
    # the old module's relative imports are of the package it sat in
    path = os.path.join(tmp, "tuning_before.py")
    with open(path, "w") as f:
        f.write(src.replace("from .", "from gflow."))
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2, help="runs of each, alternating; the fastest is kept")
    ap.add_argument("--all", action="store_true", help="every example diagram with a pid block")
    ap.add_argument("--alone", action="store_true", help="also the new search with every candidate alone")
    args = ap.parse_args(argv)
    names = list(CASES) if args.all else list(DEFAULT_CASES)
    with tempfile.TemporaryDirectory() as tmp:
        old = before_module(tmp)
        for name in names:
            path, output, extra = CASES[name]
            print(f"{name}: gflow tune {path} --output {output} {' '.join(extra)}".rstrip())
            after, before, alone = [], [], []
            for _ in range(args.repeat):
                after.append(run_case(path, output, extra))
                if old:
                    before.append(run_case(path, output, extra, module=old))
            if args.alone:
                alone.append(run_case(path, output, extra, batch=False))
            a = min(after, key=lambda r: r["elapsed"])
            rows = [("after (batched rounds)", a)]
            if before:
                rows.append((f"before (Nelder-Mead, {BEFORE})", min(before, key=lambda r: r["elapsed"])))
            if alone:
                rows.append(("after, candidates alone", alone[0]))
            for label, r in rows:
                extra_pm = f", pm {r['pm']:.1f} deg" if r["pm"] is not None and "--min-phase-margin" in extra else ""
                print(f"  {label:<34} {r['elapsed']:6.2f} s  (search {r['wall']:5.2f} s, {r['evals']:3d} "
                      f"simulations)  cost {r['cost']:.4g}, overshoot {r['overshoot']:.2f} %{extra_pm}"
                      f"{'' if r['feasible'] else '  NOT FEASIBLE'}")
            if before:
                b = rows[1][1]
                print(f"  ratio before/after: {b['elapsed'] / a['elapsed']:.2f} end to end, "
                      f"{b['wall'] / a['wall']:.2f} search; cost after/before {a['cost'] / b['cost']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
