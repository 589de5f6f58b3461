"""`gflow compare A.csv B.csv --signal beam.y`: two runs' step metrics side by side and their largest difference."""

from __future__ import annotations

import os
import sys

from .metrics import add_metric_options, check_signal, load_run, metrics_of


def register(sub) -> None:
    p = sub.add_parser("compare", help="compare two runs: metrics side by side and the largest difference",
                       description="The step metrics of SIGNAL in two runs side by side (e.g. simulation vs "
                                   "rig, as the seed paper's Tables 1-2), their difference, and the largest "
                                   "and RMS difference between the two curves on their common time span.")
    p.add_argument("run_a", metavar="A", help="first run (CSV or NPZ)")
    p.add_argument("run_b", metavar="B", help="second run (CSV or NPZ)")
    p.add_argument("--signal", "-s", required=True, metavar="SIGNAL[,SIGNAL_B]",
                   help="the signal to compare, e.g. beam.y; 'beam.y,hall.y' when B names it differently")
    p.add_argument("--label", action="append", default=[], metavar="NAME",
                   help="column names (twice: A then B; default: the file names)")
    p.add_argument("--plot", metavar="FILE", help="also overlay the two curves in FILE.png or FILE.svg")
    add_metric_options(p)
    p.add_argument("--json", action="store_true", help="print metrics and difference as JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    from dataclasses import asdict

    from ..errors import UsageError
    from ..metrics import curve_difference, format_comparison
    from ..outputs import FIGURE_FORMATS, check_output, write_failed
    from ..plotting import signal_values

    if args.plot:
        check_output(args.plot, FIGURE_FORMATS, "--plot", command="compare")
    names = [s.strip() for s in args.signal.split(",")]
    if len(names) > 2 or not all(names):
        raise UsageError(f"error: --signal '{args.signal}': give one signal, or two separated by a comma")
    sig_a, sig_b = names[0], names[-1]
    labels = args.label or [os.path.splitext(os.path.basename(p))[0] for p in (args.run_a, args.run_b)]
    if len(labels) != 2:
        raise UsageError(f"error: --label given {len(labels)} time{'s' if len(labels) != 1 else ''}; "
                         "give it twice (A, then B) or not at all")
    if labels[0] == labels[1]:
        labels = [f"A: {labels[0]}", f"B: {labels[1]}"]
    (a, units_a), (b, units_b) = load_run(args.run_a), load_run(args.run_b)
    check_signal(a, sig_a, args.run_a)
    check_signal(b, sig_b, args.run_b)
    m_a = metrics_of(a, sig_a, args, args.run_a)
    m_b = metrics_of(b, sig_b, args, args.run_b)
    ya, yb = signal_values(a, sig_a), signal_values(b, sig_b)
    try:
        diff = curve_difference(a.t, ya, b.t, yb)
    except ValueError as e:
        raise UsageError(f"error: {e}") from None
    shown = sig_a if sig_a == sig_b else f"{sig_a} ({labels[0]}) and {sig_b} ({labels[1]})"
    if args.json:
        import json
        print(json.dumps({"signal": [sig_a, sig_b], "labels": labels, labels[0]: m_a.as_dict(),
                          labels[1]: m_b.as_dict(), "difference": asdict(diff)}, indent=2))
    else:
        print(format_comparison(shown, [m_a, m_b], labels, diff))
    if args.plot:
        from ..plotting import plot_runs
        from ..results import Result
        # one name for both curves so they overlay on one axes
        ra = Result(a.t, {sig_a: ya}, name=labels[0])
        rb = Result(b.t, {sig_a: yb}, name=labels[1])
        try:
            plot_runs([ra, rb], [sig_a], args.plot, labels=labels, units={**units_b, **units_a},
                      title=f"{shown}: {labels[0]} vs {labels[1]}")
        except ValueError as e:
            raise UsageError(f"error: {e}") from None
        except OSError as e:
            print(write_failed("compare", args.plot, e), file=sys.stderr)
            return 1
        if not args.json:
            print(f"plot -> {args.plot}")
    return 0
