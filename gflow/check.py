"""Every semantic check of a loaded diagram, all diagnostics collected before failing; flattens subsystems.

The result, a CheckedDiagram, is the flat list of atomic blocks (subsystems opened,
inports/outports inside them resolved away), each input's driving output, the signal
names that can be logged, and the simulation settings.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

from .params import PathType
from .block import REGISTRY, Block, BlockInfo, Params, convert_params, instantiate
from .errors import NOWHERE, DiagnosticSink, Pos, closest, did_you_mean
from .loader import INVALID
from .model import BlockSpec, Diagram, PortRef
from .settings import SimSettings, check_settings

STRUCTURE_TYPES = ("subsystem", "inport", "outport")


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


class _Level:
    """One diagram level while checking: its atoms, subsystems and wires' drivers."""

    def __init__(self, diagram: Diagram, prefix: str, parent: "_Level | None", name_in_parent: str):
        self.diagram = diagram
        self.prefix = prefix
        self.parent = parent
        self.name_in_parent = name_in_parent
        self.atoms: dict[str, int] = {}        # local name -> atom index
        self.subs: dict[str, _Level] = {}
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


def _sig(block: str, port: str) -> str:
    return f"{block}.{port}"


def _port_pos(ref: PortRef) -> Pos:
    """Where the port of 'block.port' is written (the loader guarantees no spaces around the '.')."""
    if ref.port is None or ref.pos.line <= 0:
        return ref.pos
    return Pos(ref.pos.file, ref.pos.line, ref.pos.col + len(ref.block) + 1)


def check_diagram(diagram: Diagram, sink: DiagnosticSink | None = None, *, target: str = "simulation",
                  overrides: dict[str, Any] | None = None) -> CheckedDiagram | None:
    """Check everything; with no sink given, raise DiagramError listing every mistake."""
    own = sink is None
    sink = sink or DiagnosticSink()
    settings = check_settings(diagram, sink, overrides or {})
    atoms: list[Atom] = []
    top = _Level(diagram, "", None, "")
    _check_level(top, atoms, sink, target)
    signals: dict[str, tuple[int, int]] = {}
    resolved = not sink.has_errors
    if resolved:
        _resolve(top, atoms, sink, signals)
        resolved = not sink.has_errors
    log = _check_log(top, atoms, signals, sink, resolved)
    units = _check_units(diagram, atoms, signals, sink, resolved)
    if sink.has_errors:
        # no plan will be built, so its loop check (E201) runs here on what is valid: all at once
        _check_loops_of_valid_part(top, atoms, sink)
    if own:
        sink.raise_if_errors()
    if sink.has_errors:
        return None
    return CheckedDiagram(diagram, atoms, signals, log, settings, target, units)


def _check_units(diagram: Diagram, atoms, signals: dict, sink: DiagnosticSink, resolved: bool) -> dict[str, str]:
    """Unit labels of signals: the blocks' declared port units, then the diagram's `units:` section."""
    units = {}
    for a in atoms:
        for p in a.info.outputs:
            if p.unit:
                units[f"{a.info.name}.{p.name}"] = p.unit
    for name, v in diagram.units.items():
        if resolved and name not in signals:
            sink.error(v.pos, "E114", f"'units' names '{name}', which is not a signal",
                       why="units label signals written 'block.port'",
                       fix=did_you_mean(name, signals) or "signals: " + ", ".join(list(signals)[:8]))
            continue
        units[name] = str(v.value)
    return units


def _block_error_pos(spec: BlockSpec, pname: str) -> Pos:
    v = spec.params.get(pname)
    return v.pos if v is not None else spec.pos


def _check_params(spec: BlockSpec, cls, sink: DiagnosticSink, qual: str) -> Params | None:
    declared = [p.name for p in cls.params]
    raw = {}
    unreadable = False
    for k, v in spec.params.items():
        if k not in declared:
            hint = did_you_mean(k, declared)
            sink.error(getattr(v, "key_pos", v.pos), "E103",
                       f"unknown parameter '{k}' on block '{qual}' ({cls.type_name})",
                       why=f"{cls.type_name} has parameters: {', '.join(declared) or 'none'}",
                       fix=hint or f"remove '{k}'; 'gflow blocks {cls.type_name}' lists the parameters")
            continue
        if v.value is INVALID:  # the loader said why
            unreadable = True
            continue
        raw[k] = v.value
    params, problems = convert_params(cls, raw)
    for pname, problem in problems:
        decl = cls.param(pname)
        if spec.params.get(pname) is not None and spec.params[pname].value is INVALID:
            continue
        if problem == "required":
            sink.error(spec.pos, "E105", f"block '{qual}' ({cls.type_name}) is missing parameter '{pname}'",
                       why=f"'{pname}' has no default: {decl.doc}" if decl.doc else f"'{pname}' has no default",
                       fix=f"add '{pname}: <{decl.type.name}{', ' + decl.unit if decl.unit else ''}>' to the block")
        else:
            constraint = decl.constraint_text()
            sink.error(_block_error_pos(spec, pname), "E106",
                       f"bad value for '{pname}' on block '{qual}' ({cls.type_name}): {problem}",
                       why=f"'{pname}' is {decl.type.name}" + (f" in {decl.unit}" if decl.unit else "")
                           + (f", {constraint}" if constraint else ""),
                       fix=f"write a {decl.type.name}" + (f" ({constraint})" if constraint else ""))
    if problems or unreadable:
        return None
    _resolve_paths(spec, cls, params)
    return params


def _resolve_paths(spec: BlockSpec, cls, params: Params) -> None:
    """Relative `path` parameters are relative to the file that writes them, as subsystems are."""
    for decl in cls.params:
        kind = getattr(decl.type, "inner", decl.type)
        value = getattr(params, decl.name, None)
        if isinstance(kind, PathType) and isinstance(value, str) and not os.path.isabs(value):
            written = spec.params.get(decl.name)
            where = written.pos.file if written is not None else ""
            if where and not where.startswith("<"):
                setattr(params, decl.name, os.path.join(os.path.dirname(where), value))


def _instantiate(spec: BlockSpec, qual: str, sink: DiagnosticSink) -> BlockInfo | None:
    cls = REGISTRY[spec.type]
    params = _check_params(spec, cls, sink, qual)
    if params is None:
        return None
    bad = False
    for pname, what, fix in cls().validate(params):
        sink.error(_block_error_pos(spec, pname), "E107", f"block '{qual}' ({cls.type_name}): {what}",
                   why=f"parameter '{pname}'", fix=fix)
        bad = True
    if bad:
        return None
    try:
        return instantiate(qual, cls, params)
    except Exception as e:  # noqa: BLE001 - parameters its checks let through: the user's to fix, not a traceback
        sink.error(spec.pos, "E107", f"block '{qual}' ({cls.type_name}) cannot be prepared: "
                   f"{type(e).__name__}: {e}", why="its parameters passed their checks but do not fit together",
                   fix="check its parameters ('gflow blocks " + cls.type_name + "')")
        return None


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
    cls = REGISTRY[spec.type]
    params = _check_params(spec, cls, sink, f"{qual} (hardware)")
    if params is not None:
        for pname, what, fix in cls().validate(params):
            sink.error(_block_error_pos(spec, pname), "E107", f"block '{qual} (hardware)' ({cls.type_name}): {what}",
                       why=f"parameter '{pname}'", fix=fix)


def _choose_spec(spec: BlockSpec, target: str) -> BlockSpec:
    if target != "hardware" or spec.hardware is None:
        return spec
    return spec.hardware


def _check_level(level: _Level, atoms: list[Atom], sink: DiagnosticSink, target: str) -> None:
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
            child = _Level(spec.subsystem, f"{qual}/", level, name)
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


def _describe_type(level: _Level, block: str) -> str:
    return level.diagram.blocks[block].type


def _port_of(level: _Level, ref: PortRef, side: str, sink: DiagnosticSink, wire_text: str) -> str | None:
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
    pos = _port_pos(ref)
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


def _backwards(level: _Level, w, sink: DiagnosticSink) -> bool:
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


def _check_wires(level: _Level, sink: DiagnosticSink) -> None:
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


def _source_block(level: _Level, block: str, port: str, depth: int = 0) -> tuple[_Level, str, str] | None:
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
        return _source_block(child, drv[0], drv[1], depth + 1)
    if kind == "inport" and level.parent is not None:
        drv = level.parent.driver.get((level.name_in_parent, block))
        if drv is None:
            return None
        return _source_block(level.parent, drv[0], drv[1], depth + 1)
    return None


def _resolve_source(level: _Level, block: str, port: str) -> tuple[int, int] | None:
    """The atom output behind the output `port` of `block` in level, through subsystems and ports."""
    found = _source_block(level, block, port)
    if found is None or found[0].kind[found[1]] != "atom":
        return None
    lv, name, out = found
    return lv.atoms[name], lv.out_ports[name].index(out)


def _check_loops_of_valid_part(top: _Level, atoms: list[Atom], sink: DiagnosticSink) -> None:
    """Algebraic loops (E201) among the valid part of a diagram that has other mistakes.

    Taken part: blocks whose feedthrough is known (atoms, and broken blocks whose type fixes it
    whatever the parameters); wires that resolve, into inputs with one wire. What is left out
    can only hide a loop, never invent one, and the plan that would report it again is not built.
    """
    from .plan import feedthrough_graph, report_algebraic_loops  # plan imports this module

    nodes: dict[tuple[_Level, str], int] = {}   # (level, local name) -> node, numbered in file order as the atoms
    where: list[tuple[_Level, str]] = []
    feedthrough: list[bool] = []

    def walk(level: _Level) -> None:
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
            found = _source_block(level, drv[0], drv[1])
            src = nodes.get(found[:2]) if found is not None else None
            if src is None:
                continue
            links.append((src, node, _sig(found[0].full(found[1]), found[2]), _sig(level.full(name), port), drv[2]))
    report_algebraic_loops(feedthrough_graph([lv.full(n) for lv, n in where], links), sink)


def _resolve_input(level: _Level, block: str, port: str) -> tuple[int, int] | None:
    """The atom output wired to the input `port` of `block` in level."""
    drv = level.driver.get((block, port))
    return None if drv is None else _resolve_source(level, drv[0], drv[1])


def _resolve(level: _Level, atoms: list[Atom], sink: DiagnosticSink, signals: dict) -> None:
    for name, kind in level.kind.items():
        if kind == "atom":
            idx = level.atoms[name]
            atom = atoms[idx]
            for i, port in enumerate(level.in_ports[name]):
                drv = level.driver.get((name, port))
                if drv is None:
                    continue
                src = _resolve_source(level, drv[0], drv[1])
                if src is None:
                    sink.error(drv[2], "E113", f"input '{level.full(name)}.{port}' has no signal behind it",
                               why=f"'{drv[0]}.{drv[1]}' leads to an unconnected subsystem port",
                               fix="connect the subsystem's port")
                    continue
                atom.drivers[i] = src
                atom.wire_pos[i] = drv[2]
            for j, port in enumerate(level.out_ports[name]):
                signals[_sig(level.full(name), port)] = (idx, j)
        elif kind == "subsystem":
            child = level.subs[name]
            _resolve(child, atoms, sink, signals)
            for port in level.out_ports[name]:
                src = _resolve_source(level, name, port)
                if src is not None:
                    signals[_sig(level.full(name), port)] = src
        elif kind == "inport":
            src = _resolve_source(level, name, "y")
            if src is not None:
                signals[_sig(level.full(name), "y")] = src
    if level.parent is None:  # a top-level outport is a sink: its name is the signal wired to it
        for name, spec in level.diagram.blocks.items():
            if level.kind.get(name) == "atom" and spec.type == "outport":
                src = _resolve_input(level, name, "u")
                if src is not None:
                    signals[name] = src


def _is_outport(level: _Level, name: str) -> bool:
    return level.kind.get(name) == "outport" or (
        level.kind.get(name) == "atom" and level.diagram.blocks[name].type == "outport")


def _default_log(top: _Level, atoms: list[Atom], signals: dict) -> list[str]:
    names = [_sig(a.info.name, p.name) for a in atoms for p in a.info.outputs]
    names += [n for n in top.diagram.blocks if _is_outport(top, n) and n in signals]
    return names


def _check_log(top: _Level, atoms: list[Atom], signals: dict, sink: DiagnosticSink, resolved: bool) -> list[str]:
    """Check every `log:` entry against the diagram (even when other parts have mistakes)."""
    if top.diagram.log is None:
        return _default_log(top, atoms, signals) if resolved else []
    out = []
    for ref in top.diagram.log:
        found = _log_entry(top, ref, sink)
        if found is None:
            continue
        name, level, local, side, port = found
        if not resolved:
            continue
        src = (_resolve_source(level, local, port) if side == "out" else _resolve_input(level, local, port))
        if src is None:
            continue  # an unconnected port: reported as such
        signals.setdefault(name, src)
        if name not in out:
            out.append(name)
    return out


def _log_entry(top: _Level, ref: PortRef, sink: DiagnosticSink):
    """(logged name, level, local block, 'out' | 'in', port) of a log entry, or None after reporting."""
    text = str(ref)
    level = top
    parts = ref.block.split("/")
    col = ref.pos.col
    for n, part in enumerate(parts):
        d = level.diagram
        here = Pos(ref.pos.file, ref.pos.line, col) if ref.pos.line else ref.pos
        if part not in d.blocks:
            where = f" in subsystem '{'/'.join(parts[:n])}'" if n else ""
            sink.error(here, "E114", f"cannot log '{text}': no block '{part}'{where}",
                       why=f"blocks{where or ' here'}: {', '.join(d.blocks) or 'none'}",
                       fix=did_you_mean(part, d.blocks) or "name a block of the diagram, e.g. "
                           f"'{next(iter(d.blocks), 'block')}.y'")
            return None
        kind = level.kind.get(part)
        if kind is None:
            return None  # the block has an error already
        if n < len(parts) - 1:
            if kind != "subsystem":
                sink.error(here, "E114", f"cannot log '{text}': '{'/'.join(parts[:n + 1])}' is not a subsystem",
                           why="'a/b.y' names the block b inside the subsystem a",
                           fix=f"write '{'/'.join(parts[:n + 1])}.<port>'")
                return None
            level = level.subs[part]
        col += len(part) + 1
    local = parts[-1]
    outs, ins = level.out_ports.get(local, ()), level.in_ports.get(local, ())
    btype = level.diagram.blocks[local].type
    if _is_outport(level, local) and ref.port in (None, "u"):
        return text, level, local, "in", "u"  # an outport logs the signal wired to it, under its name
    if ref.port is None:
        if len(outs) == 1:
            return _sig(ref.block, outs[0]), level, local, "out", outs[0]
        sink.error(ref.pos, "E114", f"cannot log '{text}': '{ref.block}' ({btype}) has "
                   f"{len(outs)} outputs", why=f"outputs: {', '.join(outs) or 'none'}",
                   fix=f"write '{ref.block}.{outs[0]}'" if outs else "log the signal wired to one of its inputs")
        return None
    if ref.port in outs:
        return text, level, local, "out", ref.port
    if ref.port in ins:
        return text, level, local, "in", ref.port  # an input: the signal wired to it
    near = closest(ref.port, outs + ins)
    sink.error(_port_pos(ref), "E114", f"cannot log '{text}': '{ref.block}' ({btype}) has no port '{ref.port}'",
               why=f"outputs: {', '.join(outs) or 'none'}; inputs: {', '.join(ins) or 'none'}",
               fix=f"did you mean '{ref.block}.{near}'?" if near else
                   (f"write '{ref.block}.{outs[0]}'" if outs else "choose one of its ports"))
    return None
