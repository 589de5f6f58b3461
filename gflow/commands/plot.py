"""`gflow plot RUN... [SIGNAL...] -o fig.png`: logged signals against time, runs overlaid, axes by unit."""

from __future__ import annotations

import os
import sys

RUN_EXTENSIONS = (".csv", ".npz")


def register(sub) -> None:
    p = sub.add_parser("plot", help="plot logged signals of one or more runs to PNG, SVG or PDF",
                       description="Plot signals of runs written by 'gflow run --out' against time, one axes "
                                   "per unit, several runs overlaid (a signal identical in all runs, such as "
                                   "the reference, is drawn once). Arguments ending in .csv/.npz are runs, "
                                   "the others signal names.")
    p.add_argument("items", nargs="+", metavar="RUN|SIGNAL", help="run files, then optionally signal names")
    p.add_argument("--signal", "-s", action="append", default=[], metavar="SIGNAL",
                   help="a signal to plot (repeatable; default: every signal of the first run)")
    p.add_argument("--out", "-o", metavar="FILE", help="FILE.png, FILE.svg or FILE.pdf (default: FIRST_RUN.png)")
    p.add_argument("--label", action="append", default=[], metavar="NAME",
                   help="legend name of each run, in order (default: the file names)")
    p.add_argument("--units", action="append", default=[], metavar="SIGNAL=UNIT,...",
                   help="units for the axis labels and grouping, e.g. beam.y=mm,ref.y=mm,sat.y=V")
    p.add_argument("--title", help="figure title (default: the run labels); '' for none")
    p.add_argument("--size", type=_parse_size, metavar="WxH", help="figure size in inches (default 8x4.5 for one axes)")
    p.add_argument("--dpi", type=int, default=150, help="resolution of a PNG (default 150)")
    p.add_argument("--xlim", type=_parse_pair, metavar="T0,T1", help="time window, s")
    p.add_argument("--x", metavar="COLUMN", help="a sweep's CSV (gflow sweep): the parameter on the x axis")
    p.add_argument("--y", metavar="COLUMN", help="a sweep's CSV: the metric on the y axis (e.g. overshoot)")
    p.set_defaults(func=run)


def _parse_size(text: str) -> tuple[float, float]:
    import argparse
    try:
        w, h = (float(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}': write width x height in inches, e.g. 8x4.5") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"'{text}': sizes must be positive")
    return w, h


def _parse_pair(text: str) -> tuple[float, float]:
    import argparse
    try:
        a, b = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}': write two times, e.g. 0,0.5") from None
    if not b > a:
        raise argparse.ArgumentTypeError(f"'{text}': the end must be after the start")
    return a, b


def parse_units(items: list[str]) -> dict[str, str]:
    from ..errors import UsageError
    out = {}
    for item in items:
        for part in item.split(","):
            if not part.strip():
                continue
            if "=" not in part:
                raise UsageError(f"error: --units '{part}' needs '='\n  fix: write --units beam.y=mm,sat.y=V")
            name, unit = part.split("=", 1)
            out[name.strip()] = unit.strip()
    return out


def run(args) -> int:
    from ..errors import UsageError
    from ..outputs import FIGURE_FORMATS, check_output, write_failed
    from ..plotting import plot_runs
    from .metrics import check_signal, load_run

    runs = [i for i in args.items if i.lower().endswith(RUN_EXTENSIONS) or os.path.isfile(i)]
    signals = [i for i in args.items if i not in runs] + args.signal
    if not runs:
        raise UsageError("error: no run file given\n  fix: gflow plot run.csv [SIGNAL...] -o fig.png "
                         "(write run.csv with gflow run DIAGRAM --out run.csv)")
    out = args.out or os.path.splitext(os.path.basename(runs[0]))[0] + ".png"
    check_output(out, FIGURE_FORMATS, "-o", command="plot")
    from ..sweep import is_sweep_csv, plot_sweep_file  # a sweep's rows: y against x over its variants
    if len(runs) == 1 and is_sweep_csv(runs[0]):
        print(f"plot -> {plot_sweep_file(runs[0], args.x, args.y, args.out, title=args.title, size=args.size, dpi=args.dpi)}")
        return 0
    if args.x or args.y:
        raise UsageError("error: --x and --y plot the CSV of a sweep (gflow sweep ... --out sweep.csv)")
    loaded = [load_run(p) for p in runs]
    results = [r for r, _ in loaded]
    labels = args.label or [os.path.splitext(os.path.basename(p))[0] for p in runs]
    if len(labels) != len(runs):
        raise UsageError(f"error: --label given {len(labels)} times for {len(runs)} runs; "
                         "give one per run, in order, or none")
    for r, p in zip(results, runs):
        r.name = os.path.splitext(os.path.basename(p))[0]
        for s in signals:
            check_signal(r, s, p)
    units = {}
    for _, u in reversed(loaded):
        units.update(u)
    units.update(parse_units(args.units))
    try:
        plot_runs(results, signals or None, out, labels=labels, units=units, title=args.title,
                  size=args.size, dpi=args.dpi, xlim=args.xlim)
    except OSError as e:
        print(write_failed("plot", out, e), file=sys.stderr)
        return 1
    print(f"plot -> {out}")
    return 0
