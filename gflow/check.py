"""Every semantic check of a loaded diagram, all diagnostics collected before failing; flattens subsystems.

The result, a CheckedDiagram, is the flat list of atomic blocks (subsystems opened,
inports/outports inside them resolved away), each input's driving output, the signal
names that can be logged, and the simulation settings. Its parts: each block's parameters
go through gflow.resolve, each diagram level is a gflow.levels.Level, the `log:` and `units:`
sections are gflow.check_log's, and algebraic loops gflow.loops' (run here only on the valid
part of a diagram that has other mistakes; otherwise gflow.plan finds them).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from .block import REGISTRY, Block, BlockInfo
from .errors import NOWHERE, DiagnosticSink, Pos, closest, did_you_mean
from .loader import INVALID
from .check_log import check_log, check_units
from .levels import Level, port_pos, resolve_input, resolve_source, sig, source_block
from .loops import feedthrough_graph, report_algebraic_loops
from .model import BlockSpec, Diagram, PortRef
from .resolve import Resolved, resolve_spec
from .settings import SimSettings, check_settings


@dataclass
class Atom:
    """One block that runs: its resolved info, its entry, and its inputs' drivers."""

    info: BlockInfo
    spec: BlockSpec
    drivers: list[tuple[int, int] | None] = field(default_factory=list)  # (atom, output index)
    wire_pos: list[Pos] = field(default_factory=list)                    # where each input's wire is written


@dataclass
class CheckedDiagram:
    diagram: Diagram
    atoms: list[Atom]
    signals: dict[str, tuple[int, int]]  # 'block.port' (full names and aliases) -> (atom, output)
    log: list[str]
    settings: SimSettings
    target: str = "simulation"
    units: dict[str, str] = field(default_factory=dict)  # logged signal -> unit label

    @property
    def names(self) -> list[str]:
        return [a.info.name for a in self.atoms]


def check_diagram(diagram: Diagram, sink: DiagnosticSink | None = None, *, target: str = "simulation",
                  overrides: dict[str, Any] | None = None) -> CheckedDiagram | None:
    """Check everything; with no sink given, raise DiagramError listing every mistake."""
    own = sink is None
    sink = sink or DiagnosticSink()
    settings = check_settings(diagram, sink, overrides or {})
    atoms: list[Atom] = []
    top = Level(diagram, "", None, "")
    _check_level(top, atoms, sink, target)
    signals: dict[str, tuple[int, int]] = {}
    resolved = not sink.has_errors
    if resolved:
        _resolve(top, atoms, sink, signals)
        resolved = not sink.has_errors
    log = check_log(top, atoms, signals, sink, resolved)
    units = check_units(diagram, atoms, signals, sink, resolved)
    if sink.has_errors and settings.algebraic_loops == "error":
        # no plan will be built, so its loop check (E201) runs here on what is valid: all at once
        _check_loops_of_valid_part(top, atoms, sink)
    if own:
        sink.raise_if_errors()
    if sink.has_errors:
        return None
    return CheckedDiagram(diagram, atoms, signals, log, settings, target, units)


def _block_error_pos(spec: BlockSpec, pname: str) -> Pos:
    v = spec.params.get(pname)
    return v.pos if v is not None else spec.pos


def _resolve_entry(spec: BlockSpec, cls, sink: DiagnosticSink, qual: str, upto: str = "prepare") -> Resolved | None:
    """Resolve a block entry's parameters (gflow.resolve), reporting every problem: E103 an unknown
    parameter, E105 a missing one, E106 a bad value, E107 a relation or a failed prepare."""
    declared = [p.name for p in cls.params]
    unreadable = False
    for k, v in spec.params.items():
        if k not in declared:
            hint = did_you_mean(k, declared)
            sink.error(getattr(v, "key_pos", v.pos), "E103",
                       f"unknown parameter '{k}' on block '{qual}' ({cls.type_name})",
                       why=f"{cls.type_name} has parameters: {', '.join(declared) or 'none'}",
                       fix=hint or f"remove '{k}'; 'gflow blocks {cls.type_name}' lists the parameters")
        elif v.value is INVALID:  # the loader said why
            unreadable = True
    res = resolve_spec(spec, cls, name=qual, upto="convert" if unreadable else upto)
    for problem in res.problems:
        _report_problem(spec, cls, qual, problem, sink)
    return None if unreadable or not res.ok else res


def _report_problem(spec: BlockSpec, cls, qual: str, problem, sink: DiagnosticSink) -> None:
    pname = problem.param
    if problem.stage == "validate":
        sink.error(_block_error_pos(spec, pname), "E107", f"block '{qual}' ({cls.type_name}): {problem.what}",
                   why=f"parameter '{pname}'", fix=problem.fix)
        return
    if problem.stage == "prepare":
        sink.error(spec.pos, "E107", f"block '{qual}' ({cls.type_name}) cannot be prepared: {problem.what}",
                   why="its parameters passed their checks but do not fit together",
                   fix="check its parameters ('gflow blocks " + cls.type_name + "')")
        return
    decl = cls.param(pname)
    if spec.params.get(pname) is not None and spec.params[pname].value is INVALID:
        return  # the loader reported it
    if problem.what == "required":
        sink.error(spec.pos, "E105", f"block '{qual}' ({cls.type_name}) is missing parameter '{pname}'",
                   why=f"'{pname}' has no default: {decl.doc}" if decl.doc else f"'{pname}' has no default",
                   fix=f"add '{pname}: <{decl.type.name}{', ' + decl.unit if decl.unit else ''}>' to the block")
        return
    constraint = decl.constraint_text()
    sink.error(_block_error_pos(spec, pname), "E106",
               f"bad value for '{pname}' on block '{qual}' ({cls.type_name}): {problem.what}",
               why=f"'{pname}' is {decl.type.name}" + (f" in {decl.unit}" if decl.unit else "")
                   + (f", {constraint}" if constraint else ""),
               fix=f"write a {decl.type.name}" + (f" ({constraint})" if constraint else ""))


def _instantiate(spec: BlockSpec, qual: str, sink: DiagnosticSink) -> BlockInfo | None:
    res = _resolve_entry(spec, REGISTRY[spec.type], sink, qual)
    return None if res is None else res.info


def _check_unused_entry(spec: BlockSpec, qual: str, sink: DiagnosticSink) -> None:
    """The `hardware:` entry of a simulated block: its type and parameters, so mistakes show before a rig run."""
    if not spec.type:
        return
    if spec.type not in REGISTRY:
        sink.error(spec.type_pos if spec.type_pos.line else spec.pos, "E102",
                   f"unknown block type '{spec.type}' in the hardware entry of block '{qual}'",
                   why="'gflow blocks' lists the block types",
                   fix=did_you_mean(spec.type, sorted(REGISTRY)) or "use one of the types listed by 'gflow blocks'")
        return
    _resolve_entry(spec, REGISTRY[spec.type], sink, f"{qual} (hardware)", upto="validate")


def _choose_spec(spec: BlockSpec, target: str) -> BlockSpec:
    if target != "hardware" or spec.hardware is None:
        return spec
    return spec.hardware


def _check_level(level: Level, atoms: list[Atom], sink: DiagnosticSink, target: str) -> None:
    d = level.diagram
    types = sorted(REGISTRY)
    for name, orig in d.blocks.items():
        qual = level.full(name)
        spec = _choose_spec(orig, target)
        if spec is orig and orig.hardware is not None:
            _check_unused_entry(orig.hardware, qual, sink)
        if not spec.type:
            continue  # the loader reported the missing or unreadable type
        if spec.type not in REGISTRY:
            hint = did_you_mean(spec.type, types)
            sink.error(spec.type_pos if spec.type_pos.line else spec.pos, "E102",
                       f"unknown block type '{spec.type}' for block '{qual}'",
                       why="'gflow blocks' lists the block types",
                       fix=hint or "use one of the types listed by 'gflow blocks'")
            continue
        if spec.type == "subsystem":
            for k, v in spec.params.items():
                if k != "diagram":
                    sink.error(getattr(v, "key_pos", v.pos), "E103", f"unknown parameter '{k}' on subsystem '{qual}'",
                               why="a subsystem has one parameter, 'diagram'", fix=f"remove '{k}'")
            if spec.subsystem is None:
                continue  # the loader reported why
            level.kind[name] = "subsystem"
            child = Level(spec.subsystem, f"{qual}/", level, name)
            _check_level(child, atoms, sink, target)
            level.subs[name] = child
            level.in_ports[name] = tuple(child.inports)
            level.out_ports[name] = tuple(child.outports)
            continue
        if spec.type in ("inport", "outport") and level.parent is not None:
            _instantiate(spec, qual, sink)  # checks its parameters; resolved away when flattened
            level.kind[name] = spec.type
            if spec.type == "inport":
                level.inports.append(name)
                level.in_ports[name] = ()
                level.out_ports[name] = ("y",)
            else:
                level.outports.append(name)
                level.in_ports[name] = ("u",)
                level.out_ports[name] = ()
            continue
        info = _instantiate(spec, qual, sink)
        if info is None:
            cls = REGISTRY[spec.type]
            if cls.input_ports is Block.input_ports and cls.output_ports is Block.output_ports:
                # ports that do not depend on the parameters: its wires can still be checked
                level.kind[name] = "broken"
                level.in_ports[name] = tuple(p.name for p in cls.inputs)
                level.out_ports[name] = tuple(p.name for p in cls.outputs)
                if cls.feedthrough is Block.feedthrough and not callable(cls.direct_feedthrough):
                    level.fixed_feedthrough[name] = bool(cls.direct_feedthrough)
            continue
        level.kind[name] = "atom"
        level.atoms[name] = len(atoms)
        level.in_ports[name] = tuple(p.name for p in info.inputs)
        level.out_ports[name] = tuple(p.name for p in info.outputs)
        atoms.append(Atom(info, spec, [None] * len(info.inputs), [NOWHERE] * len(info.inputs)))
    _check_wires(level, sink)


def _describe_type(level: Level, block: str) -> str:
    return level.diagram.blocks[block].type


def _port_of(level: Level, ref: PortRef, side: str, sink: DiagnosticSink, wire_text: str) -> str | None:
    """The port a wire end names, or None after reporting why it cannot be used."""
    d = level.diagram
    if ref.block not in d.blocks:
        sink.error(ref.pos, "E110", f"wire '{wire_text}' names block '{ref.block}', which does not exist",
                   why=f"blocks here: {', '.join(d.blocks) or 'none'}",
                   fix=did_you_mean(ref.block, d.blocks) or f"add a block '{ref.block}' or correct the name")
        return None
    if ref.block not in level.kind:
        return None  # the block itself has an error already
    ports = level.out_ports[ref.block] if side == "out" else level.in_ports[ref.block]
    other = level.in_ports[ref.block] if side == "out" else level.out_ports[ref.block]
    btype = _describe_type(level, ref.block)
    qual = level.full(ref.block)
    word = "outputs" if side == "out" else "inputs"
    if ref.port is None:
        if len(ports) == 1:
            return ports[0]
        sink.error(ref.pos, "E111", f"'{ref.block}' in wire '{wire_text}' needs a port",
                   why=f"{qual} ({btype}) has {len(ports)} {word}: {', '.join(ports) or 'none'}; "
                       "the shorthand without a port works only for a block with exactly one",
                   fix=f"write '{ref.block}.{ports[0]}'" + (f" (or {', '.join(ports[1:])})" if len(ports) > 1 else "")
                       if ports else f"{qual} has no {word}: remove the wire")
        return None
    if ref.port in ports:
        return ref.port
    pos = port_pos(ref)
    if ref.port in other:
        sink.error(pos, "E104", f"'{ref.port}' is an {'input' if side == 'out' else 'output'} of "
                   f"block '{qual}' ({btype}), not an {'output' if side == 'out' else 'input'}",
                   why="a wire runs from an output (left of '->') to an input (right of '->')",
                   fix=f"swap the two ends of '{wire_text}'")
        return None
    near = closest(ref.port, ports) or (ports[0] if len(ports) == 1 else None)
    sink.error(pos, "E104", f"unknown port '{ref.port}' on block '{qual}' ({btype})",
               why=f"{btype} has {word}: {', '.join(ports) or 'none'}",
               fix=(f"write '{ref.block}.{near}' in the wire '{wire_text}'" if near
                    else f"use one of: {', '.join(ports)}" if ports else f"{qual} has no {word}: remove the wire"))
    return None


def _backwards(level: Level, w, sink: DiagnosticSink) -> bool:
    """Report a wire written from an input to an output (its two ends swapped) as one mistake."""
    src, dst = w.src, w.dst
    if src.port is None or dst.port is None or src.block not in level.kind or dst.block not in level.kind:
        return False
    if src.port in level.in_ports[src.block] and src.port not in level.out_ports[src.block] \
            and dst.port in level.out_ports[dst.block] and dst.port not in level.in_ports[dst.block]:
        sink.error(w.pos, "E104", f"the wire '{w.text}' runs backwards: '{src}' is an input and '{dst}' an output",
                   why="a wire runs from an output (left of '->') to an input (right of '->')",
                   fix=f"write '{dst} -> {src}'")
        return True
    return False


def _check_wires(level: Level, sink: DiagnosticSink) -> None:
    d = level.diagram
    for w in d.wires:
        if _backwards(level, w, sink):
            level.bad_wire_into.update((w.src.block, w.dst.block))
            continue
        sp = _port_of(level, w.src, "out", sink, w.text)
        dp = _port_of(level, w.dst, "in", sink, w.text)
        if sp is None or dp is None:
            # the block the wire was meant to reach gets no "not connected" on top
            level.bad_wire_into.add(w.dst.block if w.dst.block in d.blocks else closest(w.dst.block, d.blocks))
            continue
        key = (w.dst.block, dp)
        if key in level.driver:
            first = level.driver[key][2]
            sink.error(w.dst.pos, "E112", f"input '{w.dst.block}.{dp}' has two wires",
                       why=f"an input takes exactly one wire; the first one is at line {first.line}",
                       fix="remove one of them, or add a sum block to combine the signals")
            level.two_wires.add(key)
            continue
        level.driver[key] = (w.src.block, sp, w.pos)
    for name, kind in level.kind.items():
        if name in level.bad_wire_into or kind == "broken":
            continue  # its wire was reported already; "not connected" would say it twice
        for port in level.in_ports.get(name, ()):
            if (name, port) not in level.driver:
                spec = d.blocks[name]
                srcs = [f"{b}.{o}" for b in level.out_ports for o in level.out_ports[b] if b != name][:1]
                sink.error(spec.pos, "E113", f"input '{name}.{port}' of block '{level.full(name)}' "
                           f"({spec.type}) is not connected",
                           why="every input needs exactly one wire; unconnected inputs are not assumed zero",
                           fix=f"add a wire such as '{srcs[0] if srcs else 'src.y'} -> {name}.{port}'"
                               + (" (or a constant block)" if srcs else ""))


def _check_loops_of_valid_part(top: Level, atoms: list[Atom], sink: DiagnosticSink) -> None:
    """Algebraic loops (E201) among the valid part of a diagram that has other mistakes.

    Taken part: blocks whose feedthrough is known (atoms, and broken blocks whose type fixes it
    whatever the parameters); wires that resolve, into inputs with one wire. What is left out
    can only hide a loop, never invent one, and the plan that would report it again is not built.
    """
    nodes: dict[tuple[Level, str], int] = {}   # (level, local name) -> node, numbered in file order as the atoms
    where: list[tuple[Level, str]] = []
    feedthrough: list[bool] = []

    def walk(level: Level) -> None:
        for name in level.diagram.blocks:
            kind = level.kind.get(name)
            if kind == "subsystem":
                walk(level.subs[name])
                continue
            known = (atoms[level.atoms[name]].info.feedthrough if kind == "atom"
                     else level.fixed_feedthrough.get(name) if kind == "broken" else None)
            if known is None:
                continue
            nodes[(level, name)] = len(where)
            where.append((level, name))
            feedthrough.append(known)

    walk(top)
    links = []
    for node, (level, name) in enumerate(where):
        if not feedthrough[node]:
            continue
        for port in level.in_ports[name]:
            drv = level.driver.get((name, port))
            if drv is None or (name, port) in level.two_wires:
                continue
            found = source_block(level, drv[0], drv[1])
            src = nodes.get(found[:2]) if found is not None else None
            if src is None:
                continue
            links.append((src, node, sig(found[0].full(found[1]), found[2]), sig(level.full(name), port), drv[2]))
    report_algebraic_loops(feedthrough_graph([lv.full(n) for lv, n in where], links), sink)


def _resolve(level: Level, atoms: list[Atom], sink: DiagnosticSink, signals: dict) -> None:
    for name, kind in level.kind.items():
        if kind == "atom":
            idx = level.atoms[name]
            atom = atoms[idx]
            for i, port in enumerate(level.in_ports[name]):
                drv = level.driver.get((name, port))
                if drv is None:
                    continue
                src = resolve_source(level, drv[0], drv[1])
                if src is None:
                    sink.error(drv[2], "E113", f"input '{level.full(name)}.{port}' has no signal behind it",
                               why=f"'{drv[0]}.{drv[1]}' leads to an unconnected subsystem port",
                               fix="connect the subsystem's port")
                    continue
                atom.drivers[i] = src
                atom.wire_pos[i] = drv[2]
            for j, port in enumerate(level.out_ports[name]):
                signals[sig(level.full(name), port)] = (idx, j)
        elif kind == "subsystem":
            child = level.subs[name]
            _resolve(child, atoms, sink, signals)
            for port in level.out_ports[name]:
                src = resolve_source(level, name, port)
                if src is not None:
                    signals[sig(level.full(name), port)] = src
        elif kind == "inport":
            src = resolve_source(level, name, "y")
            if src is not None:
                signals[sig(level.full(name), "y")] = src
    if level.parent is None:  # a top-level outport is a sink: its name is the signal wired to it
        for name, spec in level.diagram.blocks.items():
            if level.kind.get(name) == "atom" and spec.type == "outport":
                src = resolve_input(level, name, "u")
                if src is not None:
                    signals[name] = src

