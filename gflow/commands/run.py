"""`gflow run DIAGRAM`: simulate a diagram (or run it on hardware) and write what it logged."""

from __future__ import annotations

import sys

from .common import (add_set_option, add_setting_options, add_target_options, parse_devices,
                     parse_sets, settings_from)


def register(sub) -> None:
    p = sub.add_parser("run", help="simulate a diagram, or run it in real time on hardware",
                       description="Simulate DIAGRAM with its solver (or run it against the hardware "
                                   "with --target hardware) and write the logged signals.")
    p.add_argument("diagram", help="the diagram file (YAML)")
    add_setting_options(p)
    add_set_option(p)
    add_target_options(p)
    p.add_argument("--out", "-o", metavar="FILE", help="write the log: FILE.csv or FILE.npz")
    p.add_argument("--plot", metavar="FILE", help="plot the logged signals to FILE.png or FILE.svg")
    p.add_argument("--metrics", metavar="SIGNAL", action="append", default=[],
                   help="print step-response metrics of SIGNAL (e.g. beam.y)")
    p.add_argument("--reference", metavar="SIGNAL",
                   help="the reference for --metrics (e.g. ref.y): its step time and final value give the "
                        "steady-state error")
    p.add_argument("--band", type=float, default=0.02, help="settling band for --metrics, a fraction (default 0.02)")
    p.add_argument("--realtime", action="store_true", help="pace the simulation by the wall clock")
    p.add_argument("--overrun", choices=("skip", "stop"), default="skip",
                   help="real time: when a tick cannot start on time, skip to the next one (default) or stop")
    p.add_argument("--quiet", "-q", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run)


def run(args) -> int:
    from .. import api
    from ..errors import UsageError
    from ..results import output_format

    if args.out:
        try:  # before running: a long run should not end in "cannot write"
            output_format(args.out)
        except ValueError as e:
            raise UsageError(f"gflow run: --out: {e}") from None
    sets = parse_sets(args.sets)
    devices = parse_devices(args.devices)
    if args.target == "hardware" or args.realtime:
        try:  # imported here: only real-time runs need it
            from ..realtime import run_realtime
        except ModuleNotFoundError as e:
            if e.name != "gflow.realtime":
                raise
            raise UsageError("gflow run: real-time runs (--realtime, --target hardware) are not available "
                             "in this installation (gflow.realtime is missing)") from None
        return run_realtime(args, sets, devices)
    model = _load(args, sets)
    for sig in args.metrics:  # before running, as --out
        if sig not in model.checked.log:
            from ..errors import did_you_mean
            raise UsageError(f"gflow run: --metrics {sig}: '{sig}' is not logged; "
                             + (did_you_mean(sig, model.checked.log) or "logged: " + ", ".join(model.checked.log)))
    if args.reference and args.reference not in model.checked.log:
        from ..errors import did_you_mean
        raise UsageError(f"gflow run: --reference {args.reference}: not logged; "
                         + (did_you_mean(args.reference, model.checked.log) or "logged: " + ", ".join(model.checked.log)))
    status = None if args.quiet or not sys.stderr.isatty() else _Status(model.settings, sys.stderr)
    result = model.run(progress=status)
    if status is not None:
        status.clear()
    return report(args, result)


class _Status:
    """A one-line status on a terminal for a run that takes longer than a second (as Simulink's
    status bar): where it is, its steps, its wall time."""

    AFTER_S, EVERY_S = 1.0, 0.25

    def __init__(self, settings, stream):
        import time
        self.clock = time.perf_counter
        self.start, self.stop = settings.start, settings.stop
        self.stream, self.wall0, self.next = stream, self.clock(), self.clock() + self.AFTER_S
        self.shown = False

    def __call__(self, t, stats):
        now = self.clock()
        if now < self.next:
            return
        self.next = now + self.EVERY_S
        done = (t - self.start) / (self.stop - self.start) if self.stop > self.start else 1.0
        self.stream.write(f"\r  t = {t:.6g} of {self.stop:g} s ({100 * done:.0f} %), {stats.steps:,} steps, "
                          f"{stats.rejected:,} rejected, {now - self.wall0:.0f} s wall   ")
        self.stream.flush()
        self.shown = True

    def clear(self):
        if self.shown:
            self.stream.write("\r\033[K")
            self.stream.flush()


def report(args, result) -> int:
    """Write and summarise a finished (or failed, or interrupted) run; the exit status."""
    out = args.out
    if out:
        try:
            result.write(out)
        except OSError as e:
            print(f"gflow run: cannot write '{out}': {e.strerror or e}", file=sys.stderr)
            return 1
    if not args.quiet:
        if result.stats is not None:
            print(result.stats.summary())
        n = len(result.names)
        print(f"logged {n} signal{'s' if n != 1 else ''} at {len(result.t)} times"
              + (f" -> {out}" if out else " (use --out FILE.csv to keep them)"))
    for sig in args.metrics if result.ok else ():  # metrics of a cut-short run would mislead
        from ..metrics import format_metrics, step_metrics
        ref = result[args.reference] if args.reference else None
        print(format_metrics(sig, step_metrics(result.t, result[sig], reference=ref, band=args.band)))
    if args.plot and len(result.t) > 1:
        from ..plotting import plot_runs
        plot_runs([result], None, args.plot)
        if not args.quiet:
            print(f"plot -> {args.plot}")
    if result.error is not None:
        print(f"{args.diagram}: {result.error}", file=sys.stderr)
        if out:
            print(f"what was logged until then is in {out}", file=sys.stderr)
        return 1
    if result.interrupted:
        print(f"interrupted at t = {result.t[-1] if len(result.t) else 0:.6g} s"
              + (f"; what was logged is in {out}" if out else ""), file=sys.stderr)
        return 130
    return 0


def _load(args, sets):
    """api.load, with the warnings shown (api.load keeps only the errors)."""
    from .. import api
    from ..compile import compile_plan
    from ..errors import DiagnosticSink, format_diagnostics

    sink = DiagnosticSink()
    diagram, checked, plan = api.check(args.diagram, settings=settings_from(args), set=sets, sink=sink)
    sink.raise_if_errors()
    if sink.items and not args.quiet:
        print(format_diagnostics(sink.items), file=sys.stderr)
    return api.Model(diagram, checked, plan, compile_plan(plan))
