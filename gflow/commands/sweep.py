"""`gflow sweep DIAGRAM --grid pid.kp=2:10:9 --random beam.den[2]=normal(5994,300) --samples 500`: a row per variant."""

from __future__ import annotations

import argparse
import sys

from .common import add_force_option, add_set_option, add_setting_options, parse_sets, settings_from


def register(sub) -> None:
    p = sub.add_parser(
        "sweep", help="parameter sweep / Monte Carlo: run many variants of a diagram, one CSV row each",
        description="Run every variant of DIAGRAM (the product of the --grid values, times --samples\n"
                    "random draws of the --random parameters) and write one row per variant: its\n"
                    "parameters, status, the step metrics of the --metrics signals, and the error of a\n"
                    "failed variant. Variants that differ only in parameter values run as one batch.\n"
                    "See docs/sweeps.md.",
        epilog="examples:\n"
               "  gflow sweep diagrams/maglev_pid.yaml --grid pid.kp=2:10:9 --grid pid.kd=0.01,0.022,0.05 \\\n"
               "      --metrics beam.y --reference ref.y --out sweep.csv --best overshoot\n"
               "  gflow sweep diagrams/maglev_pid.yaml --random 'beam.den[2]=normal(5994,300)' --samples 500 \\\n"
               "      --seed 1 --metrics beam.y --out mc.csv --workers 2\n"
               "  gflow plot sweep.csv --x pid.kp --y overshoot -o overshoot.png",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("diagram", help="the diagram file (YAML)")
    g = p.add_argument_group("variants")
    g.add_argument("--grid", action="append", default=[], metavar="BLOCK.PARAM=SPEC",
                   help="values of a parameter: start:stop:count (evenly spaced, ends included; "
                        "start:stop:count:log for log spacing) or a,b,c; BLOCK.PARAM[I] sets element I of a list, "
                        "BLOCK.PARAM[I][J] element (I, J) of a matrix")
    g.add_argument("--random", action="append", default=[], metavar="BLOCK.PARAM=DIST",
                   help="a parameter drawn per sample: normal(mu,sigma), uniform(low,high) or "
                        "lognormal(median,s) (s: standard deviation of its log)")
    g.add_argument("--samples", type=int, metavar="N", help="random draws (each grid point runs all N)")
    g.add_argument("--seed", type=int, metavar="S", help="seed of the draws (default: a new one, printed and "
                                                         "written in the CSV's seed column)")
    add_set_option(p)
    add_setting_options(p)
    add_force_option(p)
    m = p.add_argument_group("metrics")
    m.add_argument("--metrics", action="append", default=[], metavar="SIGNAL",
                   help="a logged signal whose step metrics (rise, settling, overshoot, undershoot, peak_time, "
                        "peak, final; with --reference also ess, iae, ise) become columns SIGNAL.METRIC")
    m.add_argument("--reference", metavar="SIGNAL|VALUE", help="the reference r: a logged signal or a number")
    m.add_argument("--band", type=float, default=0.02, help="settling band, a fraction of the step (default 0.02)")
    o = p.add_argument_group("output")
    o.add_argument("--out", "-o", metavar="FILE.csv", default="sweep.csv", help="the rows (default sweep.csv)")
    o.add_argument("--resume", action="store_true",
                   help="continue the sweep in --out: run only the variants not in it yet")
    o.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    o.add_argument("--best", metavar="METRIC", help="rank the variants by this metric, smallest first "
                                                    "(e.g. overshoot, settling, iae) in the summary")
    o.add_argument("--top", type=int, default=5, metavar="N", help="how many best variants the summary lists")
    o.add_argument("--keep-traces", type=int, default=0, metavar="K",
                   help="save the full traces of the best K variants (by --best) to --traces")
    o.add_argument("--trace-variants", default="", metavar="I,J,...", help="also save the traces of these variants")
    o.add_argument("--traces", metavar="FILE.npz", help="where traces go (default: --out with .npz)")
    o.add_argument("--quiet", "-q", action="store_true", help="no progress bar and no summary")
    r = p.add_argument_group("execution")
    r.add_argument("--batch", action=argparse.BooleanOptionalAction, default=True,
                   help="run variants of one structure as one batch (default); --no-batch: one by one")
    r.add_argument("--batch-size", type=int, default=None, metavar="N", help="most variants in one batch "
                                                                             "(default 1000)")
    r.add_argument("--workers", type=int, metavar="N", help="local worker processes (chunks of batches)")
    r.add_argument("--dask", action="store_true", help="run the chunks on a Dask LocalCluster (--workers "
                                                       "workers, default 2); needs gflow[dask]")
    r.add_argument("--cluster", metavar="tcp://HOST:8786", help="run the chunks on this Dask scheduler")
    p.set_defaults(func=run)


def _indices(text: str) -> list[int]:
    from ..errors import UsageError
    out = []
    for part in text.split(","):
        if part.strip():
            try:
                out.append(int(part))
            except ValueError:
                raise UsageError(f"error: --trace-variants '{text}': write variant indices, e.g. 3,17,42") from None
    return out


def run(args) -> int:
    from ..sweep import DEFAULT_BATCH_SIZE, sweep

    res = sweep(args.diagram, grid=args.grid, random=args.random, samples=args.samples, seed=args.seed,
                metrics=args.metrics, reference=args.reference, band=args.band,
                settings=settings_from(args), set=parse_sets(args.sets), out=args.out, resume=args.resume,
                overwrite=args.overwrite, workers=args.workers, dask=args.dask, cluster=args.cluster,
                batch=args.batch, batch_size=args.batch_size or DEFAULT_BATCH_SIZE,
                keep_traces=args.keep_traces, trace_variants=_indices(args.trace_variants), traces=args.traces,
                best=args.best, progress=not args.quiet, force=args.force)
    if res.interrupted:
        print(f"interrupted: {len(res.rows)} of {res.total} variants are in {args.out}; continue with the same "
              "command and --resume" + (f" (seed {res.seed})" if res.seed is not None else ""), file=sys.stderr)
        return 130
    if not args.quiet:
        print(res.summary(best=args.best, n=args.top))
    if res.rows and not res.ok:
        print(f"gflow sweep: every variant failed; the first: {res.failed[0]['error']}", file=sys.stderr)
        return 1
    return 0
