"""The `gflow` sub-commands: one module each, each with `register(subparsers)`.

A module's `register` adds its parser and sets `func=run` on it; `run(args)` returns the
exit status. Modules are imported only to build the parser; heavy imports (scipy.signal,
control, matplotlib) belong inside `run`, so `gflow run` starts fast.
"""

COMMANDS = ("run", "check", "blocks", "device", "metrics", "compare", "plot", "analyze", "draw",
            "tune", "design", "sweep", "panel", "schema")
