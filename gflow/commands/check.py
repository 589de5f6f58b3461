"""`gflow check DIAGRAM...`: report every mistake in the diagrams, with file:line:col."""

from __future__ import annotations

import sys

from .common import (add_force_option, add_set_option, add_setting_options, add_target_options, parse_sets,
                     settings_from)


def register(sub) -> None:
    p = sub.add_parser("check", help="check diagrams and report every mistake",
                       description="Load, check and plan each DIAGRAM without running it. Every mistake is "
                                   "reported as file:line:col: error[CODE]: what, with why and fix lines.")
    p.add_argument("diagrams", nargs="+", metavar="DIAGRAM")
    add_setting_options(p)
    add_set_option(p)
    add_target_options(p, ("simulation", "hardware", "deployed"),
                       "simulation (default); hardware: blocks with a 'hardware:' entry use it; deployed: that "
                       "variant as the chip would run it (gflow run --target deployed): its emit's refusals, "
                       "what is discretized, the tick's cycle estimate; with --code, the model's C")
    add_force_option(p)
    p.add_argument("--plan", action="store_true", help="also print the execution plan")
    p.add_argument("--all", action="store_true",
                   help="print every diagnostic (by default the first 100, the rest counted by code)")
    p.add_argument("--code", action="store_true",
                   help="also print the generated code of a single run (which blocks are fused as float "
                        "kernels, which are called)")
    p.add_argument("--backend", choices=("python", "c"), default="python",
                   help="with --code, which code: python (the single run's functions, the default) or c "
                        "(the C of its rhs, signals and mode check; where the diagram has none, which blocks "
                        "have no C form and why)")
    p.set_defaults(func=run)


def run(args) -> int:
    from .. import api
    from ..budget import work_diagnostics
    from ..errors import SHOWN_LIMIT, DiagnosticSink, format_diagnostics

    sets = parse_sets(args.sets)
    status = 0
    for path in args.diagrams:
        sink = DiagnosticSink()
        target = "hardware" if args.target == "deployed" else args.target  # the chip runs the hardware variant
        diagram, checked, plan = api.check(path, target=target, settings=settings_from(args), set=sets,
                                           sink=sink)
        if target == "hardware":
            from ..hardware_check import check_hardware  # swaps' ports, devices, pins; the blocks are checked above
            check_hardware(checked, sink, device_overrides=dict(
                d.split("=", 1) for d in args.devices if "=" in d), diagram=diagram)
        if checked is not None and getattr(diagram, "panel", None) is not None:  # the front panel's section
            from ..panel.spec import check_panel
            check_panel(diagram, checked, sink)
        if plan is not None and not sink.has_errors and args.target == "simulation":  # what a run refuses
            sink.extend(work_diagnostics(plan, checked.settings, force=args.force))
        model = None
        if plan is not None and not sink.has_errors and args.target == "deployed":  # what the emit refuses
            from ..deploy.emit import emit
            from ..errors import DiagramError
            try:
                model = emit(checked, plan, source=path, sets=sets)
            except DiagramError as e:
                sink.extend(e.diagnostics)
        if sink.items:
            print(format_diagnostics(sink.items, limit=None if args.all else SHOWN_LIMIT), file=sys.stderr)
        if sink.has_errors:
            status = 2
            continue
        print(f"{path}: ok ({plan.sizes()}, solver {checked.settings.solver})")
        if model is not None:
            print("\n".join(f"  {line}" for line in model.summary))
        if args.plan:
            print(plan.describe())
        if args.code and model is not None:
            print(f"/* --- model.h --- */\n{model.header}\n/* --- model.c --- */\n{model.c_source}")
        elif args.code:
            from ..compile import compile_plan
            system = compile_plan(plan)
            if args.backend == "c":
                print_c(system)
                continue
            for name, src in system.source.items():
                print(f"# --- {name} ---\n{src}")
    return status



def print_c(system) -> None:
    """The emitted C of a single run (gflow.native.emit), or the refusal naming the blocks without a C form."""
    from ..native.emit import native_source
    ns = native_source(system)
    if not ns:
        print("/* no C form (a run of this diagram takes the Python path):\n"
              + "".join(f"   block '{n}' ({t}): {why}\n" for n, t, why in ns.blocks) + "*/")
        return
    print(f"/* n_x {ns.n_x}, n_h {ns.n_h}, n_m {ns.n_m}, logged: {', '.join(ns.log_names)} */\n{ns.c_source}")
