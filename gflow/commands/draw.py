"""`gflow draw DIAGRAM -o diagram.svg`: the block diagram as a picture (SVG, PNG or PDF)."""

from __future__ import annotations

import sys

from .common import add_set_option, parse_sets


def register(sub) -> None:
    p = sub.add_parser("draw", help="draw the block diagram to SVG or PNG",
                       description="Draw DIAGRAM as a block diagram: left-to-right flow, blocks with their "
                                   "key parameters (transfer functions as fractions, sums with their signs), "
                                   "feedback wires routed underneath. Subsystems are one block each unless "
                                   "--expand opens them as framed groups. No external programs needed.")
    p.add_argument("diagram", help="the diagram file (YAML)")
    p.add_argument("-o", "--out", required=True, metavar="FILE", help="the picture: FILE.svg, FILE.png or FILE.pdf")
    p.add_argument("--expand", action="store_true", help="open subsystems as framed groups")
    p.add_argument("--dpi", type=int, default=150, help="resolution of a PNG (default 150)")
    p.add_argument("--target", choices=("simulation", "hardware"), default="simulation",
                   help="draw the blocks used under this target (hardware: the 'hardware:' entries)")
    add_set_option(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from ..draw import draw
    from ..outputs import FIGURE_FORMATS, check_output, write_failed

    check_output(args.out, FIGURE_FORMATS, "-o", command="draw")
    try:
        lay = draw(args.diagram, args.out, expand=args.expand, set=parse_sets(args.sets), target=args.target,
                   dpi=args.dpi)
    except OSError as e:
        print(write_failed("draw", args.out, e), file=sys.stderr)
        return 1
    print(f"{args.diagram}: {len(lay.boxes)} blocks, {len(lay.routes)} wires"
          + (f" ({len(lay.feedback)} feedback)" if lay.feedback else "") + f" -> {args.out}")
    return 0
