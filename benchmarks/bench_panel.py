"""The live panel's cost: what the page sustains and what it takes from the loop, with the page closed and open.

Runs diagrams/maglev_pid.yaml on the panel (gflow.panel.session, paced at real time) for a
few seconds at a 1 ms and a 5 ms tick, first with no page, then with the page open in
headless Chromium (gflow.panel.browser, 1280x800), and prints, a case a line:

- ticks run / skipped and the lateness p50 / p99 (the real-time runner's own figures);
- page updates a second (the server's frames) and points a second per scope;
- the browser's frames a second: requestAnimationFrame callbacks counted in the page.

The machine is shared and has 2 cores: the figures move with its load (printed first); the
comparison that holds is the same tick with the page closed and open, in the same run.

    python benchmarks/bench_panel.py [--seconds 5] [--ticks 0.001,0.005]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, ROOT)

from gflow.panel import browser  # noqa: E402
from gflow.panel.session import Session  # noqa: E402

MAGLEV_PID = os.path.join(ROOT, "diagrams", "maglev_pid.yaml")

COUNT_FRAMES = """
window.__gflow_frames = 0;
const step = () => { window.__gflow_frames += 1; window.requestAnimationFrame(step); };
window.requestAnimationFrame(step);
"""


def run_case(tick: float, seconds: float, chromium=None) -> dict:
    s = Session(MAGLEV_PID, settings={"output_step": tick})
    s.repeat = None        # one run throughout (the diagram's panel repeats its step every second)
    view = server = None
    if chromium is not None:
        from gflow.panel.server import PanelServer
        server = PanelServer(s, port=0).start_in_thread()
        chromium.driver.get(server.url)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not chromium.js(
                "return typeof Bokeh !== 'undefined' && Bokeh.documents.length > 0 && "
                "Bokeh.documents[0].get_model_by_name('start') != null"):
            time.sleep(0.1)
    try:
        s.start()
        time.sleep(0.5)                     # the first drawing and the first frames are not the steady state
        if chromium is not None:
            chromium.js(COUNT_FRAMES)
            view = server.views[0] if server.views else None
            f0, p0 = (view.stats.frames, dict(view.stats.points)) if view else (0, {})
        t0 = time.perf_counter()
        time.sleep(seconds)
        wall = time.perf_counter() - t0
        out = {}
        if chromium is not None:
            out["fps"] = chromium.js("return window.__gflow_frames;") / wall
            if view is not None:
                out["updates"] = (view.stats.frames - f0) / wall
                out["points"] = max(view.stats.points[j] - p0.get(j, 0) for j in view.stats.points) / wall
    finally:
        s.stop()
        if server is not None:
            server.stop()
    ticks = s.runner.ticks
    n = min(len(ticks.t_actual), len(ticks.t_nominal))
    late = np.asarray(ticks.t_actual[:n], float) - np.asarray(ticks.t_nominal[:n], float)
    late = late[np.isfinite(late)]
    out.update(ran=ticks.ran, skipped=ticks.skipped, p50=float(np.percentile(late, 50)) if late.size else np.nan,
               p99=float(np.percentile(late, 99)) if late.size else np.nan)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--ticks", default="0.001,0.005")
    args = ap.parse_args(argv)
    why = browser.missing()
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; {args.seconds:g} s a case"
          + (f"; no browser: {why}" if why else ""))
    print(f"{'tick':>6} {'page':>6} {'ticks run / skipped':>20} {'lateness p50 / p99 ms':>22} "
          f"{'updates/s':>9} {'points/s':>8} {'browser fps':>11}")
    for tick in (float(x) for x in args.ticks.split(",")):
        cases = [("closed", None)]
        b = None
        if not why:
            b = browser.Browser()
            cases.append(("open", b))
        try:
            for label, chromium in cases:
                r = run_case(tick, args.seconds, chromium)
                extra = (f"{r.get('updates', float('nan')):9.1f} {r.get('points', float('nan')):8.0f} "
                         f"{r.get('fps', float('nan')):11.1f}") if chromium is not None else ""
                print(f"{tick * 1e3:4g} ms {label:>6} {r['ran']:>10,} / {r['skipped']:<9,} "
                      f"{r['p50'] * 1e3:10.3f} / {r['p99'] * 1e3:<9.3f} {extra}")
        finally:
            if b is not None:
                b.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
