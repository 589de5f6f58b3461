"""The layering of gflow's modules: no import cycle among them, and the CLI imported by nothing below it.

Read from the source (ast), not by importing: a module's module-level imports (including
those under `if`/`try` at the top level, not those inside functions) are the edges of the
import graph; `from .x import y` is an edge to gflow.x, or to gflow.x.y when y is a module.
"""

from __future__ import annotations

import ast
import os

import networkx as nx
import pytest

import gflow

GFLOW = os.path.dirname(gflow.__file__)
BLOCKS = os.path.join(os.path.dirname(GFLOW), "blocks")  # installed as gflow.blocks


def _module_files() -> dict[str, str]:
    """gflow's modules (the block library included, under its installed name) -> file."""
    out = {}
    for pkg, root in (("gflow", GFLOW), ("gflow.blocks", BLOCKS)):
        for here, dirs, files in os.walk(root):
            dirs[:] = sorted(d for d in dirs if d != "__pycache__" and not d.startswith("."))
            rel = os.path.relpath(here, root)
            prefix = pkg if rel == "." else pkg + "." + rel.replace(os.sep, ".")
            if not os.path.exists(os.path.join(here, "__init__.py")):
                continue
            for f in sorted(files):
                if f.endswith(".py"):
                    name = prefix if f == "__init__.py" else f"{prefix}.{f[:-3]}"
                    out.setdefault(name, os.path.join(here, f))
    return out


MODULES = _module_files()


def _package(name: str) -> str:
    return name if MODULES[name].endswith("__init__.py") else name.rsplit(".", 1)[0]


def _targets(module: str, node: ast.AST) -> list[str]:
    """The gflow modules an import statement names."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name in MODULES]
    if not isinstance(node, ast.ImportFrom):
        return []
    if node.level:
        base = _package(module)
        for _ in range(node.level - 1):
            base = base.rsplit(".", 1)[0]
        base = f"{base}.{node.module}" if node.module else base
    else:
        base = node.module or ""
    out = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in MODULES]
    if len(out) < len(node.names) and base in MODULES:
        out.append(base)  # names defined in the module (or package) itself
    return out


def _imports(module: str, *, everywhere: bool) -> list[tuple[str, int]]:
    """(imported gflow module, line) of a module's imports: module level only, or every one."""
    tree = ast.parse(open(MODULES[module], encoding="utf-8").read(), MODULES[module])

    def top_level(nodes):
        for n in nodes:
            if isinstance(n, (ast.Import, ast.ImportFrom)):
                yield n
            elif isinstance(n, (ast.If, ast.Try, ast.With, ast.ExceptHandler)):
                for field in ("body", "orelse", "finalbody", "handlers"):
                    yield from top_level(getattr(n, field, None) or [])

    found = ast.walk(tree) if everywhere else top_level(tree.body)
    return [(t, n.lineno) for n in found for t in _targets(module, n)]


def import_graph() -> nx.DiGraph:
    g = nx.DiGraph()
    for m in MODULES:
        g.add_node(m)
        for t, line in _imports(m, everywhere=False):
            if t != m:
                g.add_edge(m, t, line=line)
    return g


def test_the_walk_finds_the_modules_and_their_imports():
    assert {"gflow.check", "gflow.plan", "gflow.loops", "gflow.commands.run", "gflow.blocks.control",
            "gflow.hardware.io"} <= set(MODULES)
    g = import_graph()
    assert g.has_edge("gflow.plan", "gflow.check")       # from .check import CheckedDiagram
    assert g.has_edge("gflow.check", "gflow.loops")
    assert g.has_edge("gflow.cli", "gflow.commands")     # from .commands import COMMANDS


def test_a_cycle_is_found_when_there_is_one():
    g = import_graph()
    g.add_edge("gflow.check", "gflow.plan")  # what check.py did before the loop search moved out
    assert any({"gflow.check", "gflow.plan"} <= set(c) for c in nx.simple_cycles(g))


def test_no_import_cycle_among_gflows_modules():
    g = import_graph()
    cycles = []
    for comp in nx.strongly_connected_components(g):
        if len(comp) > 1:
            cycle = next(nx.simple_cycles(g.subgraph(comp)))
            cycles.append(" -> ".join(f"{a} (line {g.edges[a, b]['line']})"
                                      for a, b in zip(cycle, cycle[1:] + cycle[:1])) + f" -> {cycle[0]}")
    assert not cycles, "import cycles:\n" + "\n".join(sorted(cycles))


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m != "gflow.cli"
                                          and m != "gflow.commands" and not m.startswith("gflow.commands.")))
def test_nothing_below_the_cli_imports_the_commands(module):
    bad = [f"line {line}: {t}" for t, line in _imports(module, everywhere=True)
           if t == "gflow.commands" or t.startswith("gflow.commands.")]
    assert not bad, f"{MODULES[module]} imports the CLI's commands: " + "; ".join(bad)


# registered type names that are also ordinary words of the engine, with what they mean there
TYPE_NAMES_AS_WORDS = {"step": "the solver setting and the stepping functions",
                       "derivative": "the block method and the state's derivative",
                       "abs": "the function of the expression form (gflow/codegen)"}
STRUCTURE = ("subsystem", "inport", "outport")  # the format's own: a subsystem and its ports


def test_the_engine_names_no_block_type():
    """Outside the block library no code tests for a block's type by name: blocks declare what
    the tools need (gflow.block, item 11). A string constant equal to a type name is such a test."""
    from gflow.library import load_library
    names = set(load_library()) - set(STRUCTURE) - set(TYPE_NAMES_AS_WORDS)
    found = []
    for module, path in MODULES.items():
        if module.startswith("gflow.blocks"):
            continue
        for node in ast.walk(ast.parse(open(path, encoding="utf-8").read())):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in names:
                found.append(f"{path}:{node.lineno}: {node.value!r}")
    assert not found, "block types named in the engine:\n" + "\n".join(found)
