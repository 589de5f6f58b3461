"""A diagram level while it is checked: its blocks' kinds and ports, its wires' drivers, and the way from a port through subsystems to the atom behind it.

The checker (gflow.check) builds one Level per diagram and subsystem and fills it; the log
and unit checks (gflow.check_log) read it. resolve_source / resolve_input follow a port
through subsystems and their inport/outport blocks to (atom index, output index).
"""

from __future__ import annotations

from .errors import Pos
from .model import Diagram, PortRef


class Level:
    """One diagram level while checking: its atoms, subsystems and wires' drivers."""

    def __init__(self, diagram: Diagram, prefix: str, parent: "Level | None", name_in_parent: str):
        self.diagram = diagram
        self.prefix = prefix
        self.parent = parent
        self.name_in_parent = name_in_parent
        self.atoms: dict[str, int] = {}        # local name -> atom index
        self.subs: dict[str, Level] = {}
        self.inports: list[str] = []           # in order of appearance
        self.outports: list[str] = []
        self.in_ports: dict[str, tuple[str, ...]] = {}   # local name -> input port names
        self.out_ports: dict[str, tuple[str, ...]] = {}
        self.kind: dict[str, str] = {}         # atom | subsystem | inport | outport (inside a subsystem)
        self.driver: dict[tuple[str, str], tuple[str, str, Pos]] = {}  # (block, input) -> (src, output, wire pos)
        self.bad_wire_into: set[str] = set()   # blocks an unusable wire was meant to reach
        self.two_wires: set[tuple[str, str]] = set()       # inputs given two wires (E112)
        self.fixed_feedthrough: dict[str, bool] = {}       # broken blocks whose type fixes their feedthrough

    def full(self, name: str) -> str:
        return f"{self.prefix}{name}"


def sig(block: str, port: str) -> str:
    """A signal's name, 'block.port'."""
    return f"{block}.{port}"


def port_pos(ref: PortRef) -> Pos:
    """Where the port of 'block.port' is written (the loader guarantees no spaces around the '.')."""
    if ref.port is None or ref.pos.line <= 0:
        return ref.pos
    return Pos(ref.pos.file, ref.pos.line, ref.pos.col + len(ref.block) + 1)


def source_block(level: Level, block: str, port: str, depth: int = 0) -> tuple[Level, str, str] | None:
    """(level, block, output) of the atom or broken block computing the output `port` of `block`
    in level, through subsystems and ports."""
    if depth > 200:
        return None
    kind = level.kind.get(block)
    if kind in ("atom", "broken"):
        return level, block, port
    if kind == "subsystem":
        child = level.subs[block]
        drv = child.driver.get((port, "u"))
        if drv is None:
            return None
        return source_block(child, drv[0], drv[1], depth + 1)
    if kind == "inport" and level.parent is not None:
        drv = level.parent.driver.get((level.name_in_parent, block))
        if drv is None:
            return None
        return source_block(level.parent, drv[0], drv[1], depth + 1)
    return None


def resolve_source(level: Level, block: str, port: str) -> tuple[int, int] | None:
    """The atom output behind the output `port` of `block` in level, through subsystems and ports."""
    found = source_block(level, block, port)
    if found is None or found[0].kind[found[1]] != "atom":
        return None
    lv, name, out = found
    return lv.atoms[name], lv.out_ports[name].index(out)


def resolve_input(level: Level, block: str, port: str) -> tuple[int, int] | None:
    """The atom output wired to the input `port` of `block` in level."""
    drv = level.driver.get((block, port))
    return None if drv is None else resolve_source(level, drv[0], drv[1])


def is_outport(level: Level, name: str) -> bool:
    """Whether the block `name` of level is an outport (a subsystem's port, or a top-level sink)."""
    return level.kind.get(name) == "outport" or (
        level.kind.get(name) == "atom" and level.diagram.blocks[name].type == "outport")
