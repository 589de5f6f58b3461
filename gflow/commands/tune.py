"""`gflow tune DIAGRAM --block pid --output beam.y`: PID gains by optimising the simulated step response."""

from __future__ import annotations

import sys

from ..tuning_search import DEFAULT_EVALS, ROUNDS
from .common import add_set_option, parse_sets


def register(sub) -> None:
    p = sub.add_parser(
        "tune", help="tune a PID's gains on the simulated loop (ITAE under an overshoot bound)",
        description="Search the gains of the pid block BLOCK that minimise the ITAE (or ISE, IAE) of the "
                    "reference-to-output step of the simulated diagram, with the overshoot at most "
                    "--overshoot %. The diagram's saturations and the PID's own limits stay in the loop, so "
                    "the gains honour them. The search runs on the log gains about the diagram's gains (zero "
                    "gains stay zero) in a few rounds, each round's candidates simulated together as one "
                    "batch; the result is verified alone with the diagram's solver settings and printed with "
                    "its metrics and a --set line.",
        epilog="example: gflow tune diagrams/maglev_pid.yaml --block pid --output beam.y --overshoot 5")
    p.add_argument("diagram", help="the diagram file (YAML)")
    p.add_argument("--block", required=True, help="the pid block to tune")
    p.add_argument("--output", required=True, metavar="SIGNAL", help="the controlled signal, e.g. beam.y")
    p.add_argument("--reference", metavar="SIGNAL", help="the setpoint (default: the source feeding the "
                   "'+' input of the sum before the pid)")
    p.add_argument("--overshoot", type=float, default=5.0, metavar="PCT", help="overshoot bound, %% (default 5)")
    p.add_argument("--method", choices=("itae", "ise", "iae"), default="itae",
                   help="the error integral to minimise (default itae)")
    p.add_argument("--min-phase-margin", type=float, metavar="DEG",
                   help="also require this phase margin of the linearized loop broken at the pid's output")
    p.add_argument("--max-evals", type=int, default=DEFAULT_EVALS, metavar="N",
                   help=f"simulations allowed, batched or alone (default {DEFAULT_EVALS}: {ROUNDS} rounds)")
    p.add_argument("--no-batch", dest="batch", action="store_false",
                   help="simulate the candidates one by one (the same search, slower; a check of the batches)")
    p.add_argument("--band", type=float, default=0.02, help="settling band for the printed metrics (default 0.02)")
    g = p.add_argument_group("search settings (default: the diagram's; the result is verified with the diagram's)")
    g.add_argument("--search-solver", metavar="NAME", help="solver for the search, e.g. rk4")
    g.add_argument("--search-step", type=float, metavar="S", help="fixed step for the search, s")
    g.add_argument("--search-stop", type=float, metavar="T", help="horizon of the search, s")
    add_set_option(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from .. import api
    from ..tuning import format_result, tune

    model = api.load(args.diagram, set=parse_sets(args.sets))
    search = {"solver": args.search_solver, "step": args.search_step, "stop": args.search_stop}
    if args.search_solver and args.search_solver in ("euler", "heun", "rk4"):
        search.update(min_step=None, max_step=None)

    def progress(n, e):
        print(f"\r  {n} simulations, best objective {e.objective:.4g}   ", end="", file=sys.stderr, flush=True)

    res = tune(model, args.block, args.output, reference=args.reference, overshoot=args.overshoot,
               method=args.method, max_evals=args.max_evals, search=search, band=args.band,
               min_phase_margin=args.min_phase_margin, batch=args.batch,
               progress=progress if sys.stderr.isatty() else None)
    if sys.stderr.isatty():
        print(file=sys.stderr)
    print(format_result(res, args.diagram))
    return 0
