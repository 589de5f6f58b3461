"""`gflow schema [--out FILE]`: the JSON Schema of the diagram format, for editors (docs/format.md, Editors)."""

from __future__ import annotations

import sys


def register(sub) -> None:
    p = sub.add_parser("schema", help="write the JSON Schema of the diagram format (for editors)",
                       description="Write the JSON Schema (draft 2020-12) of the diagram format, generated from "
                                   "the block declarations: every block type with its parameters, the settings, "
                                   "subsystems, devices, hardware swaps and the panel. YAML editors complete and "
                                   "check diagrams with it (docs/format.md, Editors); the repository keeps it in "
                                   "schema/gflow-diagram.schema.json.")
    p.add_argument("--out", "-o", metavar="FILE", help="write it to FILE (default: standard output)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..errors import UsageError
    from ..outputs import write_failed
    from ..schema import schema_text

    text = schema_text()
    if args.out is None:
        sys.stdout.write(text)
        return 0
    if not args.out.lower().endswith(".json"):
        raise UsageError(f"gflow schema: --out '{args.out}': a JSON Schema is a .json file\n"
                         f"  fix: name it e.g. gflow-diagram.schema.json")
    try:
        with open(args.out, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
    except OSError as e:
        print(write_failed("schema", args.out, e), file=sys.stderr)
        return 1
    print(f"{args.out}: the diagram schema, {text.count(chr(10))} lines")
    return 0
