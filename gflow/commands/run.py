"""`gflow run DIAGRAM`: simulate a diagram, or run it in real time (paced, or on hardware), and write and report what it logged."""

from __future__ import annotations

import sys

from .common import (add_discretize_option, add_force_option, add_set_option, add_setting_options, add_target_options, parse_devices,
                     parse_sets, settings_from)


def register(sub) -> None:
    p = sub.add_parser("run", help="simulate a diagram, or run it in real time on hardware",
                       description="Simulate DIAGRAM with its solver (or run it against the hardware "
                                   "with --target hardware) and write the logged signals.")
    p.add_argument("diagram", help="the diagram file (YAML)")
    add_setting_options(p)
    add_set_option(p)
    add_target_options(p, ("simulation", "hardware", "deployed"),
                       "simulation (default); hardware: blocks with a 'hardware:' entry use it, the loop runs on "
                       "this computer; deployed: that variant compiled into the Nano's firmware and run there "
                       "(--device NAME=sim for the simulated chip; docs/deploy.md)")
    p.add_argument("--set-at", dest="set_at", action="append", default=[], metavar="T:BLOCK.PARAM=VALUE",
                   help="--target deployed: change a tunable parameter on the running board at t = T s")
    add_discretize_option(p)
    add_force_option(p)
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
    p.add_argument("--baud", type=int, metavar="N",
                   help="--target hardware: the baud of the LINX devices, instead of their entries' (e.g. 115200)")
    p.add_argument("--backend", choices=("auto", "c", "python"), default=None,
                   help="auto (default; $GFLOW_BACKEND overrides): the loop in C where the diagram has a C form, "
                        "a C compiler exists and the solver is explicit, else in Python, the summary says why; "
                        "c: C or refuse (exit 2); python: the Python loop")
    p.add_argument("--quiet", "-q", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..outputs import FIGURE_FORMATS, RUN_FORMATS, check_output

    if args.out:  # before running: a long run should not end in "cannot write"
        check_output(args.out, RUN_FORMATS, "--out", command="run")
    if args.plot:
        check_output(args.plot, FIGURE_FORMATS, "--plot", command="run")
    if getattr(args, "baud", None) is not None and args.target != "hardware":
        from ..errors import UsageError
        raise UsageError(f"gflow run: --baud {args.baud}: "
                         + ("the deployed image's link runs at 500000 baud" if args.target == "deployed"
                            else "a simulation has no link") + "\n  fix: add --target hardware, or leave --baud out")
    sets = parse_sets(args.sets)
    devices = parse_devices(args.devices)
    if args.target == "deployed":
        return _run_deployed(args, sets, devices)
    if args.set_at or args.discretize:
        from ..errors import UsageError
        raise UsageError("gflow run: --set-at and --discretize are for --target deployed\n"
                         "  fix: add --target deployed, or use --set")
    if args.target == "hardware" or args.realtime:
        return _run_realtime(args, sets, devices)
    model = _load(args, sets)
    _check_logged(args, model.checked.log)  # before running, as --out
    status = None if args.quiet or not sys.stderr.isatty() else _Status(model.settings, sys.stderr)
    result = model.run(progress=status, force=args.force, backend=args.backend)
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


def _check_logged(args, log) -> None:
    """--metrics and --reference name logged signals (UsageError otherwise)."""
    from ..errors import UsageError, did_you_mean

    for sig in args.metrics:
        if sig not in log:
            raise UsageError(f"gflow run: --metrics {sig}: '{sig}' is not logged; "
                             + (did_you_mean(sig, log) or "logged: " + ", ".join(log)))
    if args.reference and args.reference not in log:
        raise UsageError(f"gflow run: --reference {args.reference}: not logged; "
                         + (did_you_mean(args.reference, log) or "logged: " + ", ".join(log)))


def _run_realtime(args, sets: dict, devices: dict) -> int:
    """`gflow run --target hardware` / `--realtime`: check, bind, run paced, report; the exit status."""
    from ..errors import UsageError, format_diagnostics
    from ..hardware.realtime import RealtimeRun, prepare_run, tick_period

    out = args.out
    streamed = out if out and out.lower().endswith(".csv") else (out + ".part.csv" if out else None)
    baud = getattr(args, "baud", None)
    checked, plan, system, binding, sink = prepare_run(args.diagram, target=args.target, devices=devices,
                                                       settings=settings_from(args), set=sets, baud=baud)
    if baud is not None and not any(d.config.protocol == "linx" for d in binding.devices):
        raise UsageError(f"gflow run: --baud {baud}: {args.diagram} uses no LINX device\n"
                         "  fix: leave --baud out (a serial device's rate is its entry's baud)")
    if sink.items and not args.quiet:
        print(format_diagnostics(sink.items), file=sys.stderr)
    _check_logged(args, checked.log)
    if args.backend is not None:
        system.backend = args.backend  # the runner's Simulation takes it (gflow.native.segment.choose)
    T = tick_period(checked, plan, checked.settings)
    if args.target == "hardware" and not binding.devices and not args.quiet:
        print(f"{args.diagram}: no hardware block: the run is paced by the wall clock but talks to no board",
              file=sys.stderr)
    if not args.quiet:
        names = ", ".join(d.describe() for d in binding.devices) or "no device"
        print(f"{args.diagram}: real time, tick {T * 1e3:g} ms, {names}; Ctrl-C stops", file=sys.stderr)
    try:
        runner = RealtimeRun(system, checked.settings, T, binding.devices, policy=args.overrun or "skip",
                             out=streamed, status=not args.quiet)
    except ValueError as e:
        raise UsageError(f"gflow run: {e}") from None
    rt = runner.run()
    return report(args, rt.result, rt, streamed)


def _run_deployed(args, sets: dict, devices: dict) -> int:
    """`gflow run --target deployed` (gflow.deploy.run): emit, build, load, start, stream, stop."""
    from ..deploy.run import parse_set_at, run as run_deployed

    rt = run_deployed(args.diagram, devices=devices, settings=settings_from(args), sets=sets,
                      set_at=parse_set_at(args.set_at), method=args.discretize, quiet=args.quiet)
    return report(args, rt.result, rt)


def report(args, result, rt=None, streamed: str | None = None) -> int:
    """Write and summarise a finished (or failed, or interrupted) run; the exit status.

    result: the run's Result; rt: the RealtimeResult of a real-time run (its clock, devices
    and safe stop are reported too), whose log was streamed to `streamed` as it went.
    """
    import os

    out = args.out
    if rt is not None and not len(result.t):
        out = None      # no tick ran: no file (an earlier one of that name is left as it was)
    if out and streamed != out:
        try:
            result.write(out)
            if streamed and os.path.exists(streamed):
                os.remove(streamed)
        except OSError as e:
            print(f"gflow run: cannot write '{out}': {e.strerror or e}", file=sys.stderr)
            if rt is None:
                return 1
    if not args.quiet:
        summary = rt.summary() if rt is not None else result.stats.summary() if result.stats is not None else ""
        if summary:
            print(summary)
        n = len(result.names)
        kept = (f" -> {out}" if out else f" (no tick ran: no {args.out} written)" if args.out
                else " (use --out FILE.csv to keep them)")
        print(f"logged {n} signal{'s' if n != 1 else ''} at {len(result.t)} {'ticks' if rt is not None else 'times'}"
              + kept)
    for problem in rt.safety if rt is not None else ():
        print(f"warning: {problem}", file=sys.stderr)
    for sig in args.metrics if result.ok else ():  # metrics of a cut-short run would mislead
        from ..metrics import format_metrics, step_metrics
        ref = result[args.reference] if args.reference else None
        print(format_metrics(sig, step_metrics(result.t, result[sig], reference=ref, band=args.band)))
    if args.plot and len(result.t) > 1:
        from ..plotting import plot_runs
        try:
            plot_runs([result], None, args.plot)
        except OSError as e:  # checked before the run; a full disk is still possible
            print(f"gflow run: cannot write '{args.plot}': {e.strerror or e}", file=sys.stderr)
            return 1
        if not args.quiet:
            print(f"plot -> {args.plot}")
    return _ending(args, result) if rt is None else _realtime_ending(args, rt)


def _ending(args, result) -> int:
    """How a simulation ended, on stderr when it did not finish; the exit status."""
    out = args.out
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


def _realtime_ending(args, rt) -> int:
    """How a real-time run ended and whether its outputs were left safe; the exit status."""
    out = args.out
    zeroed = ("no device was opened, no output driven" if not rt.driven and rt.ended == "failed" else
              "every output set to 0" if not rt.safety else "NOT every output could be set to 0")
    kept = ("" if not out else f"; no tick ran, so no {out} was written" if not len(rt.result.t)
            else f"; what was logged until then is in {out}")
    if rt.ended == "failed":
        print(f"{args.diagram}: {rt.message}", file=sys.stderr)
        print(f"the run failed; {zeroed}{kept}", file=sys.stderr)
    elif rt.ended in ("interrupted", "terminated"):
        print(f"{rt.message}; {zeroed}{kept.replace(' until then', '')}", file=sys.stderr)
    elif not args.quiet:
        print(f"done: {rt.message}; {zeroed}")
    return rt.exit_status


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
