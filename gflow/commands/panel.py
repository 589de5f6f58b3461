"""`gflow panel DIAGRAM`: the live front panel in the browser: the diagram with probes, scopes, knobs, start and stop."""

from __future__ import annotations

import sys

from .common import (add_discretize_option, add_set_option, add_setting_options, add_target_options,
                     parse_devices, parse_sets, settings_from)

TARGETS = ("simulation", "hardware", "deployed")


def register(sub) -> None:
    p = sub.add_parser(
        "panel", help="the live front panel in a browser: scopes, knobs, start/stop, probes on the diagram",
        description="Serve DIAGRAM's front panel on a local web page and open it: the diagram with each wire's "
                    "value, scopes of the logged signals, a slider and a field for each control (the `panel:` "
                    "section's, or every tunable parameter of the controller blocks), start, stop and reset, "
                    "the run's status and downloads of its CSV and of the diagram with the knobs' values. The "
                    "loop runs in real time (the runner of `gflow run --target hardware`); a knob's new value "
                    "is applied at the next tick. Under --target deployed the loop runs on the board itself (its "
                    "firmware, built from the diagram) and a knob writes its parameter slots. Under --target "
                    "hardware or deployed, stop and every other way out set the outputs to 0. Ctrl-C ends the server.",
        epilog="example: gflow panel diagrams/maglev_pid.yaml   "
               "(or --target hardware --device nano=socket://127.0.0.1:5555 against `gflow device serve`)")
    p.add_argument("diagram", help="the diagram file (YAML)")
    add_target_options(p, TARGETS,
                       "simulation (default): the model, paced by the wall clock; hardware: the board, blocks with a "
                       "'hardware:' entry use it, the loop runs here; deployed: that variant compiled into the "
                       "Nano's firmware and run there, this page its front panel (--device nano=sim for the "
                       "simulated chip; docs/panel.md)")
    add_discretize_option(p)
    p.add_argument("--host", default="127.0.0.1",
                   help="the address to serve on (default 127.0.0.1: this computer only)")
    p.add_argument("--port", type=int, default=5006, help="the port to serve on (default 5006; 0: any free port)")
    p.add_argument("--no-browser", dest="browser", action="store_false", help="do not open a browser")
    p.add_argument("--speed", default="1",
                   help="a simulation's pace: simulated seconds per wall-clock second (default 1: real time; "
                        "e.g. 0.1 for slow motion, 10, or 'max': as fast as it goes); a run on hardware is "
                        "always at real time")
    add_setting_options(p)   # --stop: when a run ends by itself (default 600 s); --output-step: the tick
    add_set_option(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from ..errors import UsageError
    if args.discretize and args.target != "deployed":
        raise UsageError("gflow panel: --discretize is for --target deployed (the blocks compiled into the board)\n"
                         "  fix: leave it out, or add --target deployed")
    try:
        import bokeh  # noqa: F401  (an optional dependency)
    except ImportError:
        raise UsageError("gflow panel needs Bokeh, which is not installed\n"
                         "  fix: pip install 'gflow[panel]'") from None
    speed = _speed(args.speed)
    if speed != 1.0 and args.target != "simulation":
        raise UsageError(f"gflow panel: --speed {args.speed} applies to a simulation; a run on hardware goes at "
                         "the board's pace\n  fix: leave out --speed, or use --target simulation")
    if args.stop is not None and not args.stop > 0:
        raise UsageError(f"gflow panel: --stop must be a positive time, got {args.stop:g}")
    from ..panel.server import PanelServer
    from ..panel.session import Session

    if args.target == "deployed":   # the loop on the board; its refusals (E460-E465) before the server starts
        from ..panel.deployed import DeployedSession
        session = DeployedSession(args.diagram, devices=parse_devices(args.devices), settings=settings_from(args),
                                  sets=parse_sets(args.sets), stop=args.stop, method=args.discretize)
    else:
        session = Session(args.diagram, target=args.target, devices=parse_devices(args.devices),
                          settings=settings_from(args), sets=parse_sets(args.sets), stop=args.stop, speed=speed)
    if session.warnings:
        from ..errors import format_diagnostics
        print(format_diagnostics(session.warnings), file=sys.stderr)
    try:
        server = PanelServer(session, host=args.host, port=args.port)
    except OSError as e:
        raise UsageError(f"gflow panel: cannot serve on {args.host}:{args.port}: {e.strerror or e}\n"
                         "  fix: choose another --port (0: any free port)") from None
    knobs = ", ".join(session.knobs) or "none"

    def ready():
        print(f"{args.diagram}: panel at {server.url}  (controls: {knobs}; Ctrl-C ends it)", file=sys.stderr)
        if args.browser:
            import webbrowser
            webbrowser.open(server.url)

    import signal

    def terminate(signum, frame):   # SIGTERM ends the server as Ctrl-C does: the run stopped, outputs to 0
        raise KeyboardInterrupt
    signal.signal(signal.SIGTERM, terminate)
    try:
        server.run(on_ready=ready)
    except OSError as e:
        raise UsageError(f"gflow panel: cannot serve on {args.host}:{server.port}: {e.strerror or e}\n"
                         "  fix: choose another --port (0: any free port)") from None
    except KeyboardInterrupt:
        pass
    rt = session.result
    if rt is not None:
        print(rt.summary())
        print(f"{args.diagram}: {session.message}")
    return 0


def _speed(text: str) -> float:
    """--speed's value: a positive factor, or 'max' (as fast as it goes)."""
    import math
    from ..errors import UsageError
    if text.strip().lower() in ("max", "inf"):
        return math.inf
    try:
        speed = float(text)
    except ValueError:
        speed = math.nan
    if not (speed > 0 and math.isfinite(speed)):
        raise UsageError(f"gflow panel: --speed must be a positive factor or 'max', got {text!r}\n"
                         "  fix: e.g. --speed 1 (real time), --speed 0.1 (slow motion) or --speed max")
    return speed
