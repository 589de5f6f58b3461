"""The `log:` and `units:` sections of a diagram checked against its blocks: what is logged, under which name and unit.

check_log gives the logged signal names (the default: every block output, and the top level's
outports), adding entries such as inputs (the signal wired to them) to the signal table;
check_units the unit label of each signal. Every mistake is reported (E114), even when other
parts of the diagram have mistakes.
"""

from __future__ import annotations

from .errors import DiagnosticSink, Pos, closest, did_you_mean
from .levels import Level, is_outport, port_pos, resolve_input, resolve_source, sig
from .model import Diagram, PortRef


def check_units(diagram: Diagram, atoms, signals: dict, sink: DiagnosticSink, resolved: bool) -> dict[str, str]:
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


def default_log(top: Level, atoms: list, signals: dict) -> list[str]:
    names = [sig(a.info.name, p.name) for a in atoms for p in a.info.outputs]
    names += [n for n in top.diagram.blocks if is_outport(top, n) and n in signals]
    return names


def check_log(top: Level, atoms: list, signals: dict, sink: DiagnosticSink, resolved: bool) -> list[str]:
    """Check every `log:` entry against the diagram (even when other parts have mistakes)."""
    if top.diagram.log is None:
        return default_log(top, atoms, signals) if resolved else []
    out = []
    for ref in top.diagram.log:
        found = _log_entry(top, ref, sink)
        if found is None:
            continue
        name, level, local, side, port = found
        if not resolved:
            continue
        src = (resolve_source(level, local, port) if side == "out" else resolve_input(level, local, port))
        if src is None:
            continue  # an unconnected port: reported as such
        signals.setdefault(name, src)
        if name not in out:
            out.append(name)
    return out


def _log_entry(top: Level, ref: PortRef, sink: DiagnosticSink):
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
    if is_outport(level, local) and ref.port in (None, "u"):
        return text, level, local, "in", "u"  # an outport logs the signal wired to it, under its name
    if ref.port is None:
        if len(outs) == 1:
            return sig(ref.block, outs[0]), level, local, "out", outs[0]
        sink.error(ref.pos, "E114", f"cannot log '{text}': '{ref.block}' ({btype}) has "
                   f"{len(outs)} outputs", why=f"outputs: {', '.join(outs) or 'none'}",
                   fix=f"write '{ref.block}.{outs[0]}'" if outs else "log the signal wired to one of its inputs")
        return None
    if ref.port in outs:
        return text, level, local, "out", ref.port
    if ref.port in ins:
        return text, level, local, "in", ref.port  # an input: the signal wired to it
    near = closest(ref.port, outs + ins)
    sink.error(port_pos(ref), "E114", f"cannot log '{text}': '{ref.block}' ({btype}) has no port '{ref.port}'",
               why=f"outputs: {', '.join(outs) or 'none'}; inputs: {', '.join(ins) or 'none'}",
               fix=f"did you mean '{ref.block}.{near}'?" if near else
                   (f"write '{ref.block}.{outs[0]}'" if outs else "choose one of its ports"))
    return None
