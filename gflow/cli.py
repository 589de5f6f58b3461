"""`gflow ...`: the command line. Exit 0 ok, 2 a mistake in a diagram or the command line, 1 a failure while running."""

from __future__ import annotations

import argparse
import importlib
import re
import sys

from .commands import COMMANDS
from .errors import DiagramError, GflowError, did_you_mean


_INVALID_CHOICE_RE = re.compile(r"invalid choice: '(?P<word>[^']*)' \(choose from (?P<choices>.*)\)$")


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # usage mistakes exit 2 with the usage line, as argparse does
        m = _INVALID_CHOICE_RE.search(message)
        if m is not None:  # a command or a choice misspelt: did you mean, as for every name gflow checks
            choices = [c.strip().strip("'") for c in m["choices"].split(",")]
            hint = did_you_mean(m["word"], choices)
            message = message[:m.start()] + f"invalid choice: '{m['word']}'" + (
                f"; {hint}" if hint else f" (choose from {', '.join(choices)})")
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    from . import __version__
    parser = _Parser(prog="gflow", description="gflow: block-diagram dataflow engine "
                     "(check, simulate and run diagrams against a LINX board)")
    parser.add_argument("--version", action="version", version=f"gflow {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMANDS:
        importlib.import_module(f"gflow.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one command; returns the exit status (also for --help and usage mistakes)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help, --version, a usage mistake: argparse has printed why
        return e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args.func(args) or 0)
    except DiagramError as e:
        print(str(e), file=sys.stderr)
        return 2
    except GflowError as e:
        print(str(e), file=sys.stderr)
        return e.exit_status
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
