"""YAML -> Diagram model, keeping the source position of every key and value; includes subsystems.

Safe loading only: the file is composed into YAML nodes (gflow.yamlnodes: libyaml's parser
where present, within the limits of docs/format.md) and each value constructed by PyYAML's
SafeConstructor (gflow.yamlvalues); nothing in a diagram is ever evaluated as code.
Structural mistakes (E1xx) are collected in a DiagnosticSink; semantic checks live in check.py.
"""

from __future__ import annotations

import os
import re
import reprlib
from dataclasses import dataclass

import yaml

from .errors import NOWHERE, DiagnosticSink, Pos, closest, did_you_mean
from .model import BlockSpec, Diagram, PortRef, Value, Wire
from .sourcefile import SourceFileError, check_printable, decode_utf8, quote, read_bytes
from .yamlnodes import DiagramLoader, LimitError, compose  # noqa: F401 - DiagramLoader: --set reads values as files do
from .yamlvalues import MERGE_TAG, SAFE_TAGS  # noqa: F401 - re-exported
from .yamlvalues import INVALID, NodeReader, node_kind, pos_of

FORMAT_VERSION = 1
TOP_KEYS = ("gflow", "name", "description", "doc", "simulation", "blocks", "wires", "log", "units", "devices",
            "panel")
NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
ARROW_RE = re.compile(r"\s*->\s*")
ARROW_TYPO_RE = re.compile(r"\s*(=>|-+>+|=+>+|\u2192|>)\s*")  # =>, -->, ->>, an arrow sign, >
# a wire end: block or block.port; a logged signal may name a block inside subsystems (ctrl/pid.y)
REF_RE = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)(\.([A-Za-z_][A-Za-z0-9_]*))?")
LOG_REF_RE = re.compile(r"([A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*)(\.([A-Za-z_][A-Za-z0-9_]*))?")


@dataclass
class Entry(Value):
    """A `key: value` of a block or of `simulation:`: pos is the value's, key_pos the key's."""

    key_pos: Pos = NOWHERE


def _text(r: NodeReader, node, what: str, structure: bool = False) -> str:
    """The text of a name, description or doc; a doc may be a list or mapping too (shown shortened),
    a name or description not ('' after reporting it)."""
    v = r.value(node)
    if v is INVALID:
        return ""
    if isinstance(v, (list, dict)) and structure:
        return reprlib.repr(v)  # bounded, whatever its aliases repeat
    if isinstance(v, (list, dict)):
        r.sink.error(pos_of(node, r.path), "E101", f"{what} must be text", why=f"found {node_kind(node)}",
                     fix="write it on one line, or quote it")
        return ""
    return "" if v is None else str(v)


def load_diagram(path: str, sink: DiagnosticSink | None = None, *, _stack: tuple[str, ...] = ()) -> Diagram:
    """Read a diagram file; structural mistakes go to sink (a fresh one raises at the end)."""
    own = sink is None
    sink = sink or DiagnosticSink()
    diagram = Diagram(path=path)
    text = _read_source(path, sink, Pos(path))
    if text is not None:
        _parse(text, path, diagram, sink, _stack + (os.path.realpath(path),))
    if own:
        sink.raise_if_errors()
    return diagram


def _read_source(path: str, sink: DiagnosticSink, where: Pos) -> str | None:
    """The text of a diagram file, or None after reporting why it cannot be read: at where (the
    file, or the `diagram:` line that includes it), or at the byte that is not UTF-8."""
    try:
        return decode_utf8(read_bytes(path, what="diagram file"))
    except FileNotFoundError:
        sink.error(where, "E109", f"no such diagram file '{path}'", fix="check the path")
    except SourceFileError as e:
        at = Pos(path, e.line, e.col) if e.line else where
        sink.error(at, "E140" if e.line else "E109", e.what, why=e.why, fix=e.fix)
    return None


def load_diagram_text(text: str, path: str = "<diagram>", sink: DiagnosticSink | None = None) -> Diagram:
    own = sink is None
    sink = sink or DiagnosticSink()
    diagram = Diagram(path=path)
    try:
        check_printable(text)
    except SourceFileError as e:
        sink.error(Pos(path, e.line, e.col), "E140", e.what, why=e.why, fix=e.fix)
    else:
        _parse(text, path, diagram, sink, (os.path.realpath(path),))
    if own:
        sink.raise_if_errors()
    return diagram


def _parse(text: str, path: str, d: Diagram, sink: DiagnosticSink, stack: tuple[str, ...]) -> None:
    r = NodeReader(text, path, sink)
    root = r.root()
    if root is None:
        if not sink.has_errors:
            sink.error(Pos(path, 1, 1), "E101", "the diagram file is empty",
                       fix="start with 'gflow: 1', then 'blocks:' and 'wires:'")
        return
    items = r.mapping(root, "the diagram")
    if items is None:
        return
    d.pos = pos_of(root, path)
    keys = {k: (kn, vn) for k, kn, vn in items}
    for k, kn, _ in items:
        d.section_pos[k] = pos_of(kn, path)
        if k not in TOP_KEYS:
            hint = did_you_mean(k, TOP_KEYS)
            sink.error(pos_of(kn, path), "E101", f"unknown section '{k}'",
                       why="a diagram has the sections " + ", ".join(TOP_KEYS),
                       fix=hint or f"remove '{k}' or move it into a block's entry")
    if "gflow" not in keys:
        sink.error(d.pos, "E101", "missing 'gflow: 1' (the format version)",
                   why="every diagram file states the format version it is written in",
                   fix="add the line 'gflow: 1' at the top")
    else:
        vnode = keys["gflow"][1]
        v = r.value(vnode)
        if v is not INVALID and (type(v) is not int or v != FORMAT_VERSION):  # true == 1.0 == 1 in Python
            shown = str(v).lower() if isinstance(v, bool) else repr(v)
            sink.error(pos_of(vnode, path), "E101", f"unsupported format version {shown}",
                       why=f"this gflow reads format version {FORMAT_VERSION}",
                       fix=f"write 'gflow: {FORMAT_VERSION}'")
    for key in ("name", "description", "doc"):
        if key in keys:
            v = _text(r, keys[key][1], f"'{key}'", structure=key == "doc")
            if key == "name":
                d.name = v
            elif key == "description":
                d.description = v
    if not d.name:
        d.name = os.path.splitext(os.path.basename(path))[0]
    if "simulation" in keys:
        sim = r.mapping(keys["simulation"][1], "'simulation'")
        for k, kn, vn in sim or ():
            d.simulation[k] = Entry(r.value(vn), pos_of(vn, path), pos_of(kn, path))
    if "blocks" in keys:
        _parse_blocks(r, keys["blocks"][1], d, sink, stack)
    else:
        sink.error(d.pos, "E101", "missing 'blocks:' section", fix="add 'blocks:' with at least one block")
    if "wires" in keys:
        _parse_wires(r, keys["wires"][1], d, sink)
    if "log" in keys:
        d.log = _parse_log(r, keys["log"][1], sink)
    if "units" in keys:
        for k, kn, vn in r.mapping(keys["units"][1], "'units'") or ():
            v = r.value(vn)
            if not isinstance(v, str):
                sink.error(pos_of(vn, path), "E101", f"the unit of '{k}' must be text, e.g. mm or V",
                           fix=f"write '{k}: mm' (units are labels for plots and CSV headers)")
                continue
            d.units[k] = Value(v, pos_of(kn, path))
    if "panel" in keys:  # the live panel's section: its YAML node, checked by gflow.panel.spec
        d.panel = keys["panel"][1]
    if "devices" in keys:
        devs = r.mapping(keys["devices"][1], "'devices'")
        for name, kn, vn in devs or ():
            d.device_pos[name] = pos_of(kn, path)
            fields = r.mapping(vn, f"device '{name}'")
            d.devices[name] = {k: Value(r.value(v), pos_of(v, path)) for k, _, v in fields or ()}


def _parse_block(r: NodeReader, name: str, kn, vn, sink: DiagnosticSink, stack, *, what: str) -> BlockSpec | None:
    path = r.path
    spec = BlockSpec(name=name, type="", pos=pos_of(kn, path))
    fields = r.mapping(vn, what)
    if fields is None:
        return None
    for k, fkn, fvn in fields:
        if k == "type":
            v = r.value(fvn)
            spec.type_pos = pos_of(fvn, path)
            if v is INVALID or not isinstance(v, str) or not v:
                if v is not INVALID:
                    sink.error(spec.type_pos, "E102", f"the type of block '{name}' must be a block type name",
                               why=f"found {node_kind(fvn)}", fix="write e.g. 'type: gain' (see 'gflow blocks')")
                spec.type = ""
                return spec  # reported; the checker skips a block without a type
            spec.type = v
        elif k == "doc":
            spec.doc = _text(r, fvn, f"the doc of block '{name}'", structure=True)
        elif k == "hardware":
            hw = _parse_block(r, name, fkn, fvn, sink, stack, what=f"the hardware entry of block '{name}'")
            spec.hardware = hw
        else:
            spec.params[k] = Entry(r.value(fvn), pos_of(fvn, path), pos_of(fkn, path))
    if not spec.type:
        sink.error(spec.pos, "E102", f"block '{name}' has no type",
                   why="every block entry names its type", fix="add 'type: <block type>' (see 'gflow blocks')")
        return spec
    if spec.type == "subsystem":
        _resolve_subsystem(spec, sink, stack, path)
    return spec


def _resolve_subsystem(spec: BlockSpec, sink: DiagnosticSink, stack, path: str) -> None:
    ref = spec.params.get("diagram")
    if ref is not None and ref.value is INVALID:
        return
    if ref is None or not isinstance(ref.value, str):
        sink.error(spec.pos, "E105", f"subsystem '{spec.name}' needs 'diagram: FILE.yaml'",
                   why="a subsystem embeds another diagram file",
                   fix="add 'diagram: other.yaml' (relative to this file)")
        return
    target = os.path.join(os.path.dirname(path), ref.value)
    real = os.path.realpath(target)
    if real in stack:
        chain = " -> ".join(os.path.basename(s) for s in stack + (real,))
        sink.error(ref.pos, "E130", f"subsystem '{spec.name}' includes itself: {chain}",
                   why="a diagram cannot contain itself, directly or through other subsystems",
                   fix="break the cycle of 'diagram:' references")
        return
    if not os.path.exists(target):
        folder, base = os.path.split(ref.value)
        try:
            files = [f for f in os.listdir(os.path.join(os.path.dirname(path), folder) or ".")
                     if f.endswith((".yaml", ".yml"))]
        except OSError:
            files = []
        near = closest(base, files)
        near = f"did you mean '{os.path.join(folder, near) if folder else near}'?" if near else ""
        sink.error(ref.pos, "E109", f"subsystem file '{ref.value}' not found",
                   why=f"looked for {target} (paths are relative to {path})",
                   fix=near or "check the file name")
        return
    text = _read_source(target, sink, ref.pos)
    if text is not None:  # unreadable: reported, and its ports are not checked against nothing
        spec.subsystem = Diagram(path=target)
        _parse(text, target, spec.subsystem, sink, stack + (real,))


def _parse_blocks(r: NodeReader, node, d: Diagram, sink: DiagnosticSink, stack) -> None:
    items = r.mapping(node, "'blocks'")
    for name, kn, vn in items or ():
        if not NAME_RE.fullmatch(name):
            sink.error(pos_of(kn, r.path), "E108", f"'{name}' is not a valid block name",
                       why="block names are letters, digits and _, starting with a letter or _ "
                           "(a '.' would be read as a port)",
                       fix=f"rename it, e.g. '{re.sub(r'[^A-Za-z0-9_]', '_', name) or 'b'}'")
            continue
        spec = _parse_block(r, name, kn, vn, sink, stack, what=f"block '{name}'")
        if spec is not None:
            d.blocks[name] = spec


def _parse_ref(text: str, pos: Pos, sink: DiagnosticSink, what: str, pattern=REF_RE) -> PortRef | None:
    """'block' or 'block.port' (pos: where the block name starts); None after reporting a bad one."""
    m = pattern.fullmatch(text)
    if m is None:
        sink.error(pos, "E111", f"cannot read {what} '{text}'",
                   why="a signal is written 'block.port' (or just 'block' when it has one port): names of "
                       "letters, digits and _, no spaces around the '.'",
                   fix="write it as e.g. 'pid.y'")
        return None
    block, _, port = text.partition(".")
    return PortRef(block, port or None, pos)


def _parse_wires(r: NodeReader, node, d: Diagram, sink: DiagnosticSink) -> None:
    path = r.path
    if not isinstance(node, yaml.SequenceNode) or id(node) in r.bulk:  # a long list of numbers, read in bulk
        sink.error(pos_of(node, path), "E101", "'wires' must be a list of wires",
                   why=f"found a list of {len(r.bulk[id(node)])} numbers" if id(node) in r.bulk else "",
                   fix="write each wire as a list item: '  - ref.y -> err.u1'")
        return
    for item in node.value:
        p = pos_of(item, path)
        v = r.value(item)
        if v is INVALID:
            continue
        if not isinstance(item, yaml.ScalarNode) or not isinstance(v, str):
            sink.error(p, "E111", "a wire must be written 'src.port -> dst.port'",
                       why=f"found {node_kind(item)}", fix="write it as '- src.port -> dst.port'; "
                       "quote it if it contains ':' or '#'")
            continue
        text = item.value
        # column of a part of the text (exact for plain and quoted one-line scalars)
        base_col = p.col + (1 if item.style in ("'", '"') else 0)
        parts = ARROW_RE.split(text)
        if len(parts) == 1:
            typo = ARROW_TYPO_RE.split(text)
            if len(typo) == 3 and typo[0].strip() and typo[2].strip():
                # read it as meant, so its ends are still checked (and not also reported unconnected)
                sink.error(p, "E111", f"'{typo[1]}' in the wire '{text}' is not an arrow",
                           why="a wire is a source and destinations joined by '->'",
                           fix=f"write '{typo[0].strip()} -> {typo[2].strip()}'")
                arrow = text.index(typo[1], len(typo[0]))
                text = text[:arrow] + "->".ljust(len(typo[1])) + text[arrow + len(typo[1]):]
                parts = ARROW_RE.split(text)
        if len(parts) != 2 or not parts[0].strip() or not parts[1].strip():
            sink.error(p, "E111", f"cannot read the wire '{item.value}'",
                       why="a wire is one source and one or more destinations joined by '->'",
                       fix="write it as 'src.port -> dst.port' (or 'src -> dst1.u, dst2.u')")
            continue
        src_off = len(text) - len(text.lstrip())
        src = _parse_ref(parts[0].strip(), Pos(path, p.line, base_col + src_off), sink, "the wire end")
        dst_text = parts[1]
        offset = text.index(dst_text, text.index("->") + 2)
        for piece in dst_text.split(","):
            lead = len(piece) - len(piece.lstrip())
            dpos = Pos(path, p.line, base_col + offset + lead)
            offset += len(piece) + 1
            if not piece.strip():
                sink.error(dpos, "E111", f"empty destination in the wire '{text}'",
                           fix="remove the extra ',' or name the destination")
                continue
            dst = _parse_ref(piece.strip(), dpos, sink, "the wire end")
            if src is not None and dst is not None:
                d.wires.append(Wire(src, dst, p, text))


def _parse_log(r: NodeReader, node, sink: DiagnosticSink) -> list[PortRef] | None:
    path = r.path
    if isinstance(node, yaml.ScalarNode):
        v = r.value(node)
        if isinstance(v, str) and v.strip() == "all":
            return None
        node_items = [node]
    elif isinstance(node, yaml.SequenceNode) and id(node) not in r.bulk:
        node_items = node.value
    else:
        sink.error(pos_of(node, path), "E101", "'log' must be a list of signals", fix="write 'log: [ref.y, beam.y]'")
        return []
    out = []
    for item in node_items:
        v = r.value(item)
        if v is INVALID:
            continue
        if not isinstance(v, str):
            sink.error(pos_of(item, path), "E114", f"cannot read the logged signal {quote(repr(v))}",
                       fix="name it as 'block.port'")
            continue
        base_col = pos_of(item, path).col + (1 if getattr(item, "style", None) in ("'", '"') else 0)
        ref = _parse_ref(v.strip(), Pos(path, item.start_mark.line + 1, base_col + len(v) - len(v.lstrip())),
                         sink, "the logged signal", LOG_REF_RE)
        if ref is not None:
            out.append(ref)
    return out
