"""The checks of a diagram for --target hardware: swapped blocks keep their ports, devices exist and are well formed, pins and channels fit the board, one tick.

Codes (E44x): E440 unknown device, E441 bad device entry, E442 a pin or channel the board
does not have, E443 an output pin driven twice, E444 a `hardware:` entry whose ports differ,
E445 hardware blocks with different sample times, E446 --device for a device the diagram
does not have, E447 a block on a device of the wrong protocol.
"""

from __future__ import annotations

from gflow.block import REGISTRY
from gflow.errors import DiagnosticSink, Pos, did_you_mean
from gflow.hardware.boards import NANO
from gflow.hardware.device_config import PROTOCOL_KINDS, collect_entries, parse_device
from gflow.iodecl import ANALOG_IN, PWM_OUT
from gflow.resolve import resolve_spec
from gflow.samplegrid import SampleGrid

BOARD = NANO    # the board a LINX device is (gflow/hardware/boards.py)
COMMAND_LINE = Pos("<command line>")


def _param_pos(spec, name: str) -> Pos:
    v = spec.params.get(name)
    return getattr(v, "pos", spec.pos) if v is not None else spec.pos


def spec_ports(spec) -> tuple[tuple[str, ...], tuple[str, ...]] | None:
    """(input names, output names) of a block entry as written, or None when it cannot be
    known (an unknown type or bad parameters: reported by the checker itself)."""
    if spec.type == "subsystem":
        d = spec.subsystem
        if d is None:
            return None
        ins = tuple(n for n, b in d.blocks.items() if b.type == "inport")
        outs = tuple(n for n, b in d.blocks.items() if b.type == "outport")
        return ins, outs
    cls = REGISTRY.get(spec.type)
    if cls is None:
        return None
    res = resolve_spec(spec, cls)
    if not res.ok:
        return None
    return tuple(x.name for x in res.info.inputs), tuple(x.name for x in res.info.outputs)


def _check_swaps(diagram, sink: DiagnosticSink, prefix: str = "", seen=None) -> None:
    """Every block with a `hardware:` entry: the two must have the same ports, at every level used."""
    seen = set() if seen is None else seen
    if id(diagram) in seen:
        return
    seen.add(id(diagram))
    for name, spec in diagram.blocks.items():
        chosen = spec
        if spec.hardware is not None:
            chosen = spec.hardware
            a, b = spec_ports(spec), spec_ports(spec.hardware)
            if a is not None and b is not None and (set(a[0]) != set(b[0]) or set(a[1]) != set(b[1])):
                diffs = []
                for side, x, y in (("inputs", a[0], b[0]), ("outputs", a[1], b[1])):
                    if set(x) != set(y):
                        diffs.append(f"{side}: {', '.join(x) or 'none'} in simulation, {', '.join(y) or 'none'} "
                                     "on hardware")
                sink.error(spec.hardware.pos, "E444", f"the hardware entry of block '{prefix}{name}' has other "
                           "ports than the block", why="; ".join(diffs) + "; the diagram's wires must fit both",
                           fix="give both the same inport/outport blocks (or ports)")
        if chosen.subsystem is not None:
            _check_swaps(chosen.subsystem, sink, f"{prefix}{name}/", seen)


def on_ticks(t: float, tick: float) -> bool:
    """Whether t is a whole number of ticks (to the sample grid's tolerance)."""
    return SampleGrid(tick).is_hit(t)


def check_hardware(checked, sink: DiagnosticSink, device_overrides: dict | None = None, *,
                   diagram=None) -> None:
    """Report every hardware problem of a diagram checked with target='hardware'.

    checked may be None when the diagram has other mistakes: then only what needs no
    checked diagram (the swaps' ports, the --device names) is looked at, from `diagram`.
    """
    overrides = dict(device_overrides or {})
    diagram = diagram if diagram is not None else (checked.diagram if checked is not None else None)
    if diagram is None:
        return
    _check_swaps(diagram, sink)
    entries = collect_entries(diagram, "hardware")
    for name in overrides:
        if name not in entries:
            sink.error(COMMAND_LINE, "E446", f"--device {name}=...: the diagram has no device '{name}'",
                       why="devices: " + (", ".join(entries) or "none (add a devices: section)"),
                       fix=did_you_mean(name, entries) or "name one of the diagram's devices")
    if checked is None:
        return
    used: dict[str, list] = {}
    periods: dict[float, list] = {}
    for atom in checked.atoms:
        info = atom.info
        decl = info.block.hardware_io(info.params) if info.block.hardware else None
        if decl is None:
            continue
        device = decl.device
        if device not in entries:
            sink.error(_param_pos(atom.spec, "device"), "E440", f"block '{info.name}' ({info.block.type_name}) names "
                       f"device '{device}', which the diagram does not have",
                       why="devices: " + (", ".join(entries) or "none"),
                       fix=did_you_mean(device, entries) or f"add '{device}: {{protocol: linx, port: /dev/ttyUSB0}}' "
                       "to the devices: section")
        else:
            used.setdefault(device, []).append((atom, decl))
        periods.setdefault(info.timing[0], []).append(atom)
    if periods:
        # one tick, the fastest hardware period; slower blocks talk to their device every few ticks
        tick = min(periods)
        shown = ", ".join(f"{T:g} s ({', '.join(a.info.name for a in atoms)})" for T, atoms in sorted(periods.items()))
        for T, atoms in periods.items():
            for a in atoms:
                off = a.info.timing[1]
                if not on_ticks(T, tick):
                    k = max(1, round(T / tick))
                    sink.error(_param_pos(a.spec, "sample_time"), "E445", f"hardware block '{a.info.name}' runs "
                               f"every {T:g} s, which is not a whole number of ticks of {tick:g} s",
                               why=f"a real-time run ticks at the fastest hardware sample time and every device "
                                   f"is read and written on ticks: {shown}",
                               fix=f"give it a multiple of {tick:g} s (e.g. {k * tick:g}), or the same sample_time")
                elif off and not on_ticks(off, tick):
                    sink.error(_param_pos(a.spec, "offset"), "E445", f"hardware block '{a.info.name}' starts at "
                               f"{off:g} s, between two ticks of {tick:g} s",
                               why="a real-time run ticks at the fastest hardware sample time",
                               fix=f"give an offset that is a multiple of {tick:g} s (e.g. 0)")
    for name, (entry, pos) in entries.items():
        cfg, problems = parse_device(name, entry, pos, overrides.get(name))
        for where, what, why, fix in problems:
            if "has no port" in what and name not in used:
                continue  # a device nothing uses needs no port
            sink.error(where, "E441", what, why=why, fix=fix)
        if name in used:
            _check_pins(name, cfg.protocol, used[name], sink)


def _check_pins(device: str, protocol: str, used: list, sink: DiagnosticSink) -> None:
    """Each block's I/O kind fits its device's protocol, its channels are on the board, and no
    output pin is driven by two blocks."""
    driven: dict[int, str] = {}
    for atom, decl in used:
        info, spec = atom.info, atom.spec
        kind, tname = decl.kind, info.block.type_name
        if kind not in PROTOCOL_KINDS[protocol]:
            need = next(p for p, kinds in PROTOCOL_KINDS.items() if kind in kinds)
            sink.error(_param_pos(spec, "device"), "E447", f"block '{info.name}' ({tname}) is on device '{device}', "
                       f"whose protocol is {protocol}", why=f"{tname} needs a {need} device",
                       fix=f"name a device with protocol: {need}")
            continue
        allowed = BOARD.channels(kind)
        if allowed is None:
            continue  # a kind no pin table describes
        where = _param_pos(spec, decl.param)
        bad = [c for c in decl.channels if c not in allowed]
        s = "s" if len(bad) > 1 else ""
        if bad and kind == ANALOG_IN:
            sink.error(where, "E442", f"block '{info.name}': analog channel{s} {', '.join(map(str, bad))} not on a "
                       f"{BOARD.name}", why=f"a {BOARD.name} has {BOARD.has(kind)}",
                       fix=f"use channels {allowed[0]}..{allowed[-1]}")
        elif bad:
            sink.error(where, "E442", f"block '{info.name}': pin{s} {', '.join(f'D{x}' for x in bad)} cannot be "
                       f"{'PWM' if kind == PWM_OUT else 'written'} on a {BOARD.name}",
                       why=f"a {BOARD.name} has {BOARD.has(kind)}", fix="use one of " + ", ".join(map(str, allowed)))
        if decl.is_input:
            continue
        for pin in decl.channels:
            if pin in driven and pin not in bad:
                sink.error(where, "E443", f"pin D{pin} of device '{device}' is driven by '{driven[pin]}' and by "
                           f"'{info.name}'", why="an output pin takes one command a tick",
                           fix="drive each pin from one block")
            driven.setdefault(pin, info.name)
