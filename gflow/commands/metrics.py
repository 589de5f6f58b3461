"""`gflow metrics RUN --signal beam.y`: step-response metrics of logged signals, definitions printed.

Also the helpers `gflow compare` and `gflow plot` share: reading a run file (CSV headers may
carry units as `name [unit]`), finding a signal with a did-you-mean, and the metric options.
"""

from __future__ import annotations

import os

from ..errors import UsageError, did_you_mean


def add_metric_options(p) -> None:
    g = p.add_argument_group("metric definitions (MATLAB stepinfo's, explicit)")
    g.add_argument("--reference", metavar="SIGNAL|VALUE",
                   help="the reference: a logged signal (its final value is r, its first change the step "
                        "time) or a number r; gives the steady-state error |r - y_final|")
    g.add_argument("--final", type=float, metavar="V",
                   help="y_final, the steady-state value the metrics are relative to (default: last sample)")
    g.add_argument("--initial", type=float, metavar="V",
                   help="y_init, the value before the step (default: the sample before the step)")
    g.add_argument("--step-time", dest="step_time", type=float, metavar="T",
                   help="time of the step, s (default: the reference's first change, else the first sample)")
    g.add_argument("--band", type=float, default=0.02,
                   help="settling band as a fraction of |y_final - y_init| (default 0.02: 2 %%)")
    g.add_argument("--rise", type=parse_rise, default=(0.1, 0.9), metavar="LO,HI",
                   help="rise-time fractions of the step (default 0.1,0.9)")


def parse_rise(text: str) -> tuple[float, float]:
    import argparse
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}': write two fractions, e.g. 0.1,0.9") from None
    if not 0.0 <= lo < hi <= 1.0:
        raise argparse.ArgumentTypeError(f"'{text}': need 0 <= low < high <= 1")
    return lo, hi


def load_run(path: str):
    """Read a CSV/NPZ run; returns (Result, units from `name [unit]` CSV headers)."""
    from ..plotting import split_unit_header
    from ..results import read_run
    from ..sourcefile import MAX_RUN_BYTES, SourceFileError, check_regular
    try:
        check_regular(path, MAX_RUN_BYTES, "run file")
    except FileNotFoundError:
        raise UsageError(f"error: no run file '{path}'\n  fix: write one with gflow run DIAGRAM --out {path}") from None
    except SourceFileError as e:
        raise UsageError(f"error: {e.what}" + (f"\n  why: {e.why}" if e.why else "") + f"\n  fix: {e.fix}") from None
    try:
        result = read_run(path)
    except (ValueError, OSError, StopIteration, KeyError) as e:
        raise UsageError(f"error: cannot read the run '{path}': {e or 'empty file'}\n"
                         f"  why: a run file is a CSV with a first column 't' (or an NPZ) written by gflow run --out") from None
    units = {}
    data = {}
    for head, v in result.data.items():
        name, unit = split_unit_header(head)
        data[name] = v
        if unit:
            units[name] = unit
    result.data = data
    return result, units


def check_signal(result, name: str, where: str) -> None:
    """A UsageError (exit 2) naming the signals of the run and the closest one."""
    from ..plotting import has_signal
    if has_signal(result, name):
        return
    hint = did_you_mean(name, result.names)
    raise UsageError(f"error: {where} has no signal '{name}'\n"
                     f"  why: its signals are: {', '.join(result.names) or '(none)'}"
                     + (f"\n  fix: {hint}" if hint else ""))


def metrics_of(result, signal: str, args, where: str):
    """step_metrics of one signal with the command's options."""
    from ..metrics import step_metrics
    from ..plotting import signal_values
    check_signal(result, signal, where)
    ref = None
    if args.reference is not None:
        try:
            ref = float(args.reference)
        except ValueError:
            check_signal(result, args.reference, where)
            ref = signal_values(result, args.reference)
    try:
        return step_metrics(result.t, signal_values(result, signal), reference=ref, final=args.final, initial=args.initial,
                            band=args.band, rise=args.rise, step_time=args.step_time)
    except ValueError as e:
        raise UsageError(f"error: {where}, {signal}: {e}") from None


def register(sub) -> None:
    p = sub.add_parser("metrics", help="step-response metrics of logged signals (rise, settling, overshoot)",
                       description="Print rise time, peak, overshoot, undershoot, settling time and "
                                   "steady-state error of SIGNAL in a run written by 'gflow run --out', "
                                   "with the definitions and parameters used (MATLAB stepinfo's).")
    p.add_argument("run_file", metavar="RUN", help="a run: FILE.csv or FILE.npz")
    p.add_argument("--signal", "-s", action="append", required=True, metavar="SIGNAL",
                   help="the signal to measure, e.g. beam.y (repeat for several)")
    add_metric_options(p)
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..metrics import format_definitions, format_metrics

    result, _ = load_run(args.run_file)
    found = [(s, metrics_of(result, s, args, args.run_file)) for s in args.signal]
    if args.json:
        import json
        print(json.dumps({s: m.as_dict() for s, m in found}, indent=2, allow_nan=True))
        return 0
    for s, m in found:
        print(format_metrics(s, m, show_definitions=False))
    print(format_definitions(args.band, args.rise))
    return 0
