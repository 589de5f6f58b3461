"""`gflow analyze DIAGRAM --input SIG --output SIG [--loop-at SIG]`: linearize and report poles, zeros, margins."""

from __future__ import annotations

import sys

from .common import SETTING_OPTIONS, add_set_option, parse_sets, settings_from


def register(sub) -> None:
    p = sub.add_parser(
        "analyze", help="linearize a diagram: poles, zeros, DC gain, loop margins, root locus, Bode",
        description="Linearize DIAGRAM about an operating point (at rest by default: initial states, the "
                    "input at 0) and print the closed loop's poles (damping, natural frequency), zeros and "
                    "DC gain from --input to --output. With --loop-at SIG the loop is also broken at SIG: "
                    "L = -(SIG / v) with v injected where SIG is read, so the closed loop at SIG is "
                    "1/(1 + L); its gain, phase and delay margins are printed. LTI blocks are taken exactly, "
                    "static nonlinear blocks by their slope at the operating point (printed), sampled "
                    "blocks in z. Exit 2 when the diagram cannot be linearized (the blocks are named).",
        epilog="example: gflow analyze diagrams/maglev_pid.yaml --input ref.y --output beam.y "
               "--loop-at sat.y --rlocus rl.png --bode bode.png")
    p.add_argument("diagram", help="the diagram file (YAML)")
    p.add_argument("--input", required=True, metavar="SIGNAL",
                   help="where the input enters: a source's output is replaced by it (ref.y), any other "
                        "signal gets it added (a disturbance)")
    p.add_argument("--output", required=True, metavar="SIGNAL", help="the measured signal, e.g. beam.y")
    p.add_argument("--loop-at", metavar="SIGNAL", help="break the loop at this signal for L and the margins")
    p.add_argument("--at", type=float, metavar="T", help="simulate to T seconds and linearize there")
    p.add_argument("--input-value", type=float, metavar="V",
                   help="the input's operating value (default 0 at rest; with --at its value at T)")
    p.add_argument("--rlocus", metavar="FILE", help="root locus of L (needs --loop-at), PNG or SVG")
    p.add_argument("--bode", metavar="FILE", help="Bode plot of L (or of the closed loop without --loop-at)")
    p.add_argument("--step", dest="step_plot", metavar="FILE", help="step response of the linear closed loop")
    p.add_argument("--nyquist", metavar="FILE", help="Nyquist plot of L (needs --loop-at)")
    g = p.add_argument_group("simulation settings for --at (override the diagram's 'simulation:')")
    for flag, dest, typ, help_ in SETTING_OPTIONS:  # --step is the step-response plot here
        g.add_argument("--solver-step" if flag == "--step" else flag, dest=dest, type=typ, default=None,
                       help=help_)
    add_set_option(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from .. import api
    from ..errors import UsageError
    from ..outputs import FIGURE_FORMATS, check_output, write_failed

    for opt in ("rlocus", "nyquist"):
        if getattr(args, opt) and not args.loop_at:
            raise UsageError(f"gflow analyze: --{opt} needs --loop-at SIGNAL (the loop to draw)")
    for opt, dest in (("--rlocus", "rlocus"), ("--bode", "bode"), ("--step", "step_plot"), ("--nyquist", "nyquist")):
        if getattr(args, dest):  # before the work: a typo in a name should not cost the analysis
            check_output(getattr(args, dest), FIGURE_FORMATS, opt, command="analyze")
    model = api.load(args.diagram, settings=settings_from(args), set=parse_sets(args.sets))
    from ..analysis import analyze, format_report
    from ..analysis_plots import plot_bode, plot_nyquist, plot_rlocus, plot_step
    from ..linearize import linearize

    lin = linearize(model, args.input, args.output, loop_at=args.loop_at, at=args.at,
                    input_value=args.input_value)
    rep = analyze(lin)
    print(format_report(rep, args.diagram))
    span = model.settings.stop - model.settings.start
    plots = (("root locus", args.rlocus, plot_rlocus), ("Bode plot", args.bode, plot_bode),
             ("step response", args.step_plot, lambda r, p: plot_step(r, p, span)),
             ("Nyquist plot", args.nyquist, plot_nyquist))
    for what, path, plot in plots:
        if path:
            try:
                print(f"{what} -> {plot(rep, path)}")
            except OSError as e:
                print(write_failed("analyze", path, e), file=sys.stderr)
                return 1
    sys.stdout.flush()
    return 0
