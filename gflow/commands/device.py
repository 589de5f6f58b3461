"""`gflow device`: serve a virtual Nano, or show what a real or virtual board says about itself."""

from __future__ import annotations

import argparse
import sys


def register(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("device", help="run a virtual Nano, or query a LINX board",
                              description="LINX boards: a virtual Nano for tests and users without a rig, "
                                          "and the facts a board reports about itself.")
    sub = p.add_subparsers(dest="device_command", metavar="{serve,info}")
    sub.required = True

    s = sub.add_parser("serve", help="run a LINX-speaking virtual Nano until Ctrl-C",
                       description="Run a virtual Arduino Nano speaking LINX on a pty or TCP port; prints the "
                                   "path or URL to connect to on the first line, then runs until Ctrl-C.")
    s.add_argument("--listen", default="pty", metavar="pty|tcp://HOST:PORT",
                   help="a pseudo-terminal (default) or a TCP port; PORT 0 picks a free one")
    s.add_argument("--baud", type=int, default=9600, help="the listener's starting rate (default 9600)")
    s.add_argument("--latency-ms", type=float, default=1.0, help="modelled USB latency each way (default 1)")
    s.add_argument("--plant", metavar="DIAGRAM", help="a gflow diagram to simulate behind the pins: inport u = "
                                                     "coil volts (D9 - D10, 12 V), outport y = Hall volts on A0 "
                                                     "(default: the seed paper's beam)")
    s.add_argument("--offset-mm", type=float, default=None, help="the beam's operating point (default 1.0)")
    s.add_argument("--firmware", choices=("stock", "gflow"), default=None,
                   help="what the board runs: stock LINX (default, what a LabVIEW lab's Nano carries: no answer "
                        "and a restart on a custom command, RAM lost at each disconnect) or gflow's firmware "
                        "(firmware/: the 0xFC00 exchange)")
    s.add_argument("--no-custom-command", action="store_true", help=argparse.SUPPRESS)  # = --firmware stock
    s.add_argument("--fault", action="append", default=[], metavar="KIND=VALUE",
                   help="inject faults: drop=P, corrupt=P (per byte), stall=SECONDS[@START_S], "
                        "disconnect=AFTER_S, refuse-pwm=STATUS, seed=N; repeatable")
    s.set_defaults(func=run)

    i = sub.add_parser("info", help="open a session and print what the board reports",
                       description="Open a LINX session as LabVIEW does and print the board's id, name, API "
                                   "version, baud, AI reference and channel lists.")
    i.add_argument("url", help="a device path (/dev/ttyUSB0) or pyserial URL (socket://127.0.0.1:5555)")
    i.add_argument("--baud", type=int, default=9600,
                   help="the rate to open at (default 9600, where a LINX listener starts; a board left at its "
                        "maximum by an earlier session is found there too)")
    i.add_argument("--no-negotiate", action="store_true", help="stay at --baud instead of the board's maximum")
    i.add_argument("--boot-wait", type=float, default=None, metavar="S",
                   help="seconds to wait after opening (default: 2 for a device path, 0 for a URL or pty)")
    i.add_argument("--timeout", type=float, default=0.5, metavar="S", help="per-request timeout (default 0.5)")
    i.set_defaults(func=run)
    return p


def run(args) -> int:
    from gflow.errors import GflowError
    try:
        if args.device_command == "serve":
            return _serve(args)
        return _info(args)
    except GflowError as exc:
        print(str(exc), file=sys.stderr)
        return exc.exit_status


def _serve(args) -> int:
    import signal
    import threading

    from gflow.errors import UsageError
    from gflow.hardware.plants import BeamPlant
    from gflow.hardware.virtual_nano import SUPPORTED_BAUDS, Faults, VirtualNano, parse_fault

    if args.plant and args.offset_mm is not None:
        raise UsageError("--offset-mm sets the built-in beam's operating point; with --plant the diagram has its own")
    if args.no_custom_command and args.firmware == "gflow":
        raise UsageError("--no-custom-command is --firmware stock; it contradicts --firmware gflow")
    firmware = args.firmware or "stock"
    if args.baud not in SUPPORTED_BAUDS:
        raise UsageError(f"--baud {args.baud}: a Nano listener runs at one of {', '.join(map(str, SUPPORTED_BAUDS))}")
    faults = Faults()
    try:
        for text in args.fault:
            parse_fault(text, faults)
    except ValueError as exc:
        raise UsageError(f"--fault {exc}") from None
    if args.plant:
        from gflow.hardware.plants import DiagramPlant
        from gflow.errors import DiagramError
        try:
            plant = DiagramPlant(args.plant)
        except DiagramError:
            print(f"--plant {args.plant}: this diagram cannot be the plant:", file=sys.stderr)
            raise   # its diagnostics follow, exit 2
    else:
        plant = BeamPlant() if args.offset_mm is None else BeamPlant(offset_mm=args.offset_mm)
    try:
        board = VirtualNano(listen=args.listen, baud=args.baud, latency_ms=args.latency_ms, plant=plant,
                            firmware=firmware, faults=faults).start()
    except ValueError as exc:
        raise UsageError(f"--listen {args.listen}: {exc}") from None
    except OSError as exc:
        raise UsageError(f"--listen {args.listen}: cannot listen there: {exc}") from None

    # Ctrl-C (or SIGTERM) is how a user stops the board: a clean exit. Handlers are installed
    # explicitly because a shell starts background jobs with SIGINT ignored.
    done = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: done.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    print(board.url, flush=True)
    print(board.describe(), file=sys.stderr)
    print(f"connect with: gflow device info {board.url}   (Ctrl-C stops)", file=sys.stderr, flush=True)
    try:
        while not done.is_set() and not board.unplugged.is_set():
            done.wait(0.2)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        board.stop()
    s = board.stats
    print(f"virtual Nano stopped: {s['frames']} frames answered, {s['bad_checksum']} bad checksums, "
          f"{s['bad_start'] + s['bad_size']} bad starts, {s['partial_timeouts']} partial frames dropped",
          file=sys.stderr)
    return 0


def _ranges(values) -> str:
    """'0-7' for 0..7, '3, 5, 6, 9-11' for a ragged list, 'none' when empty."""
    values = sorted(values)
    if not values:
        return "none"
    parts, start, prev = [], values[0], values[0]
    for v in values[1:] + [None]:
        if v is not None and v == prev + 1:
            prev = v
            continue
        parts.append(f"{start}-{prev}" if prev - start >= 2 else ", ".join(map(str, range(start, prev + 1))))
        if v is not None:
            start = prev = v
    return ", ".join(parts)


def _info(args) -> int:
    from gflow.errors import UsageError
    from gflow.hardware.client import LinxClient

    if args.baud <= 0:
        raise UsageError(f"--baud {args.baud}: a baud rate is a positive number, e.g. 9600 or 115200")
    with LinxClient.open(args.url, args.baud, boot_wait_s=args.boot_wait, negotiate_baud=not args.no_negotiate,
                         timeout_s=args.timeout) as nano:
        info = nano.info
        extra = {kind: nano.channels(kind) for kind in ("qe", "uart", "i2c", "spi", "can")}
        family, dev = info.device_id
        known = "Arduino Nano" if (family, dev) == (0x02, 0x05) else ("Arduino" if family == 0x02 else "")
        rows = [
            ("port", f"{info.url}"),
            ("name", info.name),
            ("firmware", info.firmware),
            ("device id", f"family 0x{family:02X}, id 0x{dev:02X}" + (f" ({known})" if known else "")),
            ("LINX API", ".".join(map(str, info.api_version))),
            ("baud", f"{info.baud} (board maximum {info.max_baud}; opened at {args.baud})"),
            ("AI reference", f"{info.ai_reference_uv / 1e6:.6g} V ({info.ai_reference_uv} uV)"),
        ]
        rows += [(f"{kind.upper()} channels", _ranges(chans)) for kind, chans in info.channels.items()]
        rows += [(f"{kind.upper()} channels", _ranges(chans)) for kind, chans in extra.items()]
        rows.append(("gflow 0xFC00", {True: "supported (one frame a control cycle)",
                                      False: "not used (plain LINX: two frames a control cycle)",
                                      None: "not asked"}[info.exchange_supported]))
        rows.append(("link", nano.stats.summary()))
        width = max(len(k) for k, _ in rows)
        for key, value in rows:
            print(f"{key:<{width}}  {value}")
    return 0
