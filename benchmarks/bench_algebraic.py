"""What solving an algebraic loop costs a run: a loop solved by Newton against its closed form written out.

    python benchmarks/bench_algebraic.py [--repeat 5]

The same closed loop, 0..2 s by rk4 at a fixed 1e-4 s step (20,000 steps), twice:
  (a) a proportional controller whose gain kp sits inside an inner algebraic loop
      (fb = e - d y, y = kp fb: y = kp e / (1 + kp d)), solved at every evaluation
      (linear: the exact Jacobian, one Newton iteration);
  (b) the same with a saturation inside the inner loop, which never saturates
      (the Jacobian by differences);
  (c) the inner loop written out by hand as its closed form, a gain kp / (1 + kp d): no loop.
All three on the Python path (a loop has no C form: gflow.native; (c) in C is printed too).
Each is timed warm, median of --repeat runs; the ratios to (c) are printed, and the final values
(equal to 1e-9) so a fast wrong answer shows. The machine is shared and noisy: read the ratios.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))

import gflow  # noqa: E402

KP, D = 4.0, 0.5
HEAD = """\
gflow: 1
simulation: {stop: 2.0, solver: rk4, step: 1.0e-4, output_step: 1.0e-3}
blocks:
  ref:   {type: step}
  err:   {type: sum, signs: "+-"}
  plant: {type: transfer_function, num: [3.0], den: [1.0, 2.0, 1.0]}
"""
LOOPED = HEAD + f"""\
  fb:    {{type: sum, signs: "+-"}}
  k:     {{type: gain, k: {KP}}}
  d:     {{type: gain, k: {D}}}
EXTRA
wires: [ref.y -> err.u1, plant.y -> err.u2, err.y -> fb.u1, d.y -> fb.u2, fb.y -> k.u, WIRES]
log: [plant.y]
"""
LINEAR = LOOPED.replace("EXTRA\n", "").replace("WIRES", "k.y -> d.u, k.y -> plant.u")
SATURATED = LOOPED.replace("EXTRA", "  sat:   {type: saturation, lower: -100.0, upper: 100.0}").replace(
    "WIRES", "k.y -> sat.u, sat.y -> d.u, sat.y -> plant.u")
CLOSED = HEAD + f"""\
  k:     {{type: gain, k: {KP / (1 + KP * D)!r}}}
wires: [ref.y -> err.u1, plant.y -> err.u2, err.y -> k.u, k.y -> plant.u]
log: [plant.y]
"""


def timed(text: str, repeat: int, backend: str = "python") -> tuple[float, float, str]:
    with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as f:
        f.write(text)
    try:
        model = gflow.load(f.name)
        model.run(backend=backend)  # warm
        times, r = [], None
        for _ in range(repeat):
            t0 = time.perf_counter()
            r = model.run(backend=backend)
            times.append(time.perf_counter() - t0)
        loops = "; ".join(c.line() for c in r.stats.loops) or "no loop"
        return statistics.median(times), float(r["plant.y"][-1]), loops
    finally:
        os.unlink(f.name)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    base, y_c, _ = timed(CLOSED, args.repeat)
    print(f"(c) closed form written out      {base * 1e3:8.1f} ms   plant.y(2) = {y_c:.12f}")
    try:
        c_time, _, _ = timed(CLOSED, args.repeat, backend="auto")
        print(f"    (c) on the default backend      {c_time * 1e3:8.1f} ms")
    except Exception as e:  # noqa: BLE001 - no C compiler: the Python figures stand alone
        print(f"    (c) on the default backend: {e}")
    for tag, text in (("(a) linear loop, exact Jacobian ", LINEAR), ("(b) saturation, by differences ", SATURATED)):
        t, y, loops = timed(text, args.repeat)
        print(f"{tag} {t * 1e3:8.1f} ms   plant.y(2) = {y:.12f}   {t / base:5.2f} x (c)   |dy| = {abs(y - y_c):.1e}")
        print(f"    {loops}")


if __name__ == "__main__":
    main()
