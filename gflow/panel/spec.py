"""The `panel:` section of a diagram: the live panel's controls and scopes, checked against the diagram.

    panel:
      window: 2.0                          # s, the scopes' time window (default 5)
      repeat: 1.0                          # s: the run starts again from t = 0 every 1 s (optional)
      controls:
        - {param: pid.kp, range: [0, 20], step: 0.05, label: "Kp"}
        - {param: ref.final, range: [0, 1], value: 0.5}   # the panel starts at 0.5
        - pid.ki                           # range, step and label from the parameter's value
      scopes:
        - {signals: [ref.y, beam.y], title: "beam", window: 1.0}

Without the section the panel offers every tunable parameter of the controller blocks (the
blocks whose family is `control`) and the set points (the source blocks' parameters that are
not times), and a scope per unit with every logged signal. Mistakes
are collected in a DiagnosticSink with the node's file:line:col (E160-E165).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import yaml

from ..errors import DiagnosticSink, Pos, did_you_mean
from ..loader import DiagramLoader, pos_of
from .knobs import Knob, default_range, knob_for, tunable_params

PANEL_KEYS = ("window", "repeat", "controls", "scopes")
CONTROL_KEYS = ("param", "range", "step", "label", "value")
SCOPE_KEYS = ("signals", "title", "window")
DEFAULT_WINDOW_S = 5.0
CONTROLLER_FAMILY = "control"
SOURCE_FAMILY = "sources"
TIME_UNIT = "s"


@dataclass
class Scope:
    """One strip chart: its signals (logged names), their unit, its title and time window (s)."""

    signals: list[str]
    title: str
    unit: str = ""
    window: float = DEFAULT_WINDOW_S


@dataclass
class Panel:
    """What the page shows: the knobs, the scopes, the default window; declared: from a `panel:` section."""

    knobs: list[Knob] = field(default_factory=list)
    scopes: list[Scope] = field(default_factory=list)
    window: float = DEFAULT_WINDOW_S
    declared: bool = False
    repeat: float | None = None   # s of simulated time after which a run starts again from t = 0


class _Reader:
    """Plain values out of YAML nodes, with their positions, as the diagram's loader reads them."""

    def __init__(self, path: str, sink: DiagnosticSink):
        self.path, self.sink = path, sink
        self.loader = DiagramLoader("")

    def pos(self, node) -> Pos:
        return pos_of(node, self.path)

    def value(self, node):
        try:
            return self.loader.construct_object(node, deep=True)
        except (yaml.YAMLError, ValueError, TypeError) as e:
            self.sink.error(self.pos(node), "E160", f"cannot read this value: {e}", fix="write a number, text or list")
            return None

    def mapping(self, node, what: str, keys: tuple[str, ...]) -> dict | None:
        """{key: (key node, value node)} of a mapping, unknown keys reported with a did-you-mean."""
        if not isinstance(node, yaml.MappingNode):
            self.sink.error(self.pos(node), "E160", f"{what} must be a mapping (key: value lines)",
                            fix=f"write {what} as 'key: value' entries: " + ", ".join(keys))
            return None
        out = {}
        for kn, vn in node.value:
            key = str(self.value(kn))
            if key not in keys:
                self.sink.error(self.pos(kn), "E165", f"unknown key '{key}' in {what}",
                                why=f"{what} has the keys " + ", ".join(keys),
                                fix=did_you_mean(key, keys) or f"remove '{key}'")
                continue
            out[key] = (kn, vn)
        return out

    def number(self, node, what: str, positive: bool = False) -> float | None:
        v = self.value(node)
        if isinstance(v, str):
            try:
                v = float(v)  # 1e-4 is text to PyYAML, a number to a diagram
            except ValueError:
                pass
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or (positive and v <= 0):
            self.sink.error(self.pos(node), "E163", f"{what} must be a {'positive ' if positive else ''}number",
                            why=f"found {v!r}", fix=f"write {what} as a number, e.g. 2.0")
            return None
        return float(v)


def check_panel(diagram, checked, sink: DiagnosticSink) -> Panel:
    """The panel of a checked diagram: its `panel:` section checked, or the defaults."""
    node = getattr(diagram, "panel", None)
    if node is None:
        return default_panel(checked)
    r = _Reader(diagram.path, sink)
    items = r.mapping(node, "'panel'", PANEL_KEYS)
    if items is None:
        return default_panel(checked)
    window = DEFAULT_WINDOW_S
    if "window" in items:
        window = r.number(items["window"][1], "the panel's window (s)", positive=True) or DEFAULT_WINDOW_S
    panel = Panel(window=window, declared=True)
    if "repeat" in items:
        panel.repeat = r.number(items["repeat"][1], "the panel's repeat period (s)", positive=True)
    if "controls" in items:
        panel.knobs = _controls(r, items["controls"][1], checked)
    else:
        panel.knobs = default_knobs(checked)
    if "scopes" in items:
        panel.scopes = _scopes(r, items["scopes"][1], checked, window)
    else:
        panel.scopes = default_scopes(checked, window)
    return panel


def default_panel(checked) -> Panel:
    return Panel(default_knobs(checked), default_scopes(checked, DEFAULT_WINDOW_S))


def default_knobs(checked) -> list[Knob]:
    """Every tunable parameter of the controller blocks, and the levels of the sources (set points:
    their parameters that are not times), each with a range about its value."""
    out = []
    for i, a in enumerate(checked.atoms):
        cls = type(a.info.block)
        if cls.family not in (CONTROLLER_FAMILY, SOURCE_FAMILY):
            continue
        for name, value in tunable_params(a).items():
            if cls.family == SOURCE_FAMILY and cls.param(name).unit == TIME_UNIT:
                continue  # a time places an event the run has planned for: not a set point
            lo, hi, step = default_range(value, type(a.info.block).param(name))
            out.append(knob_for(checked, i, name, value, lo, hi, step))
    return out


def default_scopes(checked, window: float) -> list[Scope]:
    """One scope per unit, in the log's order; signals without a unit share one."""
    groups: dict[str, list[str]] = {}
    for name in checked.log:
        groups.setdefault(checked.units.get(name, ""), []).append(name)
    return [Scope(names, ", ".join(names), unit, window) for unit, names in groups.items()]


def _list(r: _Reader, node, what: str) -> list:
    if not isinstance(node, yaml.SequenceNode):
        r.sink.error(r.pos(node), "E160", f"{what} must be a list", fix=f"write {what} as '- ...' lines")
        return []
    return node.value


def _controls(r: _Reader, node, checked) -> list[Knob]:
    out, seen = [], set()
    names = {a.info.name: i for i, a in enumerate(checked.atoms)}
    for item in _list(r, node, "'panel: controls'"):
        fields = ({"param": (item, item)} if isinstance(item, yaml.ScalarNode)
                  else r.mapping(item, "a control", CONTROL_KEYS))
        if fields is None:
            continue
        if "param" not in fields:
            r.sink.error(r.pos(item), "E160", "a control needs 'param: BLOCK.PARAM'", fix="e.g. {param: pid.kp}")
            continue
        pnode = fields["param"][1]
        key = str(r.value(pnode))
        knob = _resolve(r, pnode, key, names, checked)
        if knob is None:
            continue
        if key in seen:
            r.sink.error(r.pos(pnode), "E161", f"'{key}' has two controls", fix="keep one of them")
            continue
        seen.add(key)
        lo, hi, step = default_range(knob.value, type(checked.atoms[knob.atom].info.block).param(knob.param))
        if "range" in fields:
            rn = fields["range"][1]
            pair = [r.number(n, "a range's end") for n in rn.value] if isinstance(rn, yaml.SequenceNode) else []
            if len(pair) != 2 or None in pair or not pair[0] < pair[1]:
                r.sink.error(r.pos(rn), "E163", f"the range of '{key}' must be [low, high] with low < high",
                             fix=f"e.g. range: [{lo:g}, {hi:g}]")
                continue
            lo, hi = pair
            step = (hi - lo) / 200
        if "step" in fields:
            step = r.number(fields["step"][1], f"the step of '{key}'", positive=True) or step
        if not lo <= knob.value <= hi:
            r.sink.error(r.pos(fields.get("range", fields["param"])[1]), "E163",
                         f"'{key}' is {knob.value:g}, outside its range [{lo:g}, {hi:g}]",
                         fix="widen the range to include the diagram's value")
            continue
        knob.lo, knob.hi, knob.step = lo, hi, step
        if "value" in fields:
            vnode = fields["value"][1]
            start = r.number(vnode, f"the starting value of '{key}'")
            if start is None:
                continue
            if not lo <= start <= hi:
                r.sink.error(r.pos(vnode), "E163", f"the starting value {start:g} of '{key}' is outside its range "
                             f"[{lo:g}, {hi:g}]", fix="give a value inside the range, or widen the range")
                continue
            knob.start = start
        if "label" in fields:
            knob.label = str(r.value(fields["label"][1]))
        out.append(knob)
    return out


def _resolve(r: _Reader, pnode, key: str, names: dict, checked) -> Knob | None:
    """The knob `key` names, or None with the mistake reported (unknown block or parameter, not tunable)."""
    pos = r.pos(pnode)
    block, _, param = key.rpartition(".")
    if not block or block not in names:
        r.sink.error(pos, "E161", f"no block '{block or key}' for the control '{key}'",
                     fix=did_you_mean(block or key, names) or "blocks: " + ", ".join(names))
        return None
    i = names[block]
    a = checked.atoms[i]
    cls = type(a.info.block)
    if cls.param(param) is None:
        declared = [p.name for p in cls.params]
        r.sink.error(pos, "E161", f"{cls.type_name} has no parameter '{param}'",
                     fix=did_you_mean(param, declared) or "its parameters: " + ", ".join(declared))
        return None
    tunable = tunable_params(a)
    if param not in tunable:
        r.sink.error(pos, "E162", f"'{key}' cannot be a control",
                     why="a control sets one number while the loop runs; this parameter is not a number "
                         "there, is an initial value, or changing it changes the block's states, ports or "
                         "sample times",
                     fix=("tunable parameters of " + block + ": " + ", ".join(tunable)) if tunable
                     else f"{block} has no tunable parameter; restart with --set {key}=VALUE")
        return None
    value = tunable[param]
    return knob_for(checked, i, param, value, *default_range(value, cls.param(param)))


def _scopes(r: _Reader, node, checked, window: float) -> list[Scope]:
    out = []
    for item in _list(r, node, "'panel: scopes'"):
        fields = r.mapping(item, "a scope", SCOPE_KEYS)
        if fields is None:
            continue
        if "signals" not in fields:
            r.sink.error(r.pos(item), "E160", "a scope needs 'signals: [BLOCK.PORT, ...]'", fix="e.g. signals: [beam.y]")
            continue
        sn = fields["signals"][1]
        nodes = sn.value if isinstance(sn, yaml.SequenceNode) else [sn]
        signals = []
        for n in nodes:
            name = str(r.value(n))
            if name in checked.log:
                signals.append(name)
            elif name in checked.signals:
                r.sink.error(r.pos(n), "E164", f"'{name}' is not logged, so no scope can show it",
                             fix=f"add {name} to the diagram's log: [{', '.join(checked.log + [name])}]")
            else:
                r.sink.error(r.pos(n), "E164", f"no signal '{name}' for a scope",
                             fix=did_you_mean(name, checked.log) or "logged: " + ", ".join(checked.log))
        if not signals:
            continue
        units = {checked.units.get(s, "") for s in signals}
        if len(units) > 1:
            r.sink.error(r.pos(sn), "E164", "a scope's signals must share one unit (its axis is in it)",
                         why=", ".join(f"{s} in {checked.units.get(s) or 'no unit'}" for s in signals),
                         fix="give each unit its own scope")
            continue
        unit = units.pop()
        title = str(r.value(fields["title"][1])) if "title" in fields else ", ".join(signals)
        w = r.number(fields["window"][1], "a scope's window (s)", positive=True) if "window" in fields else None
        out.append(Scope(signals, title, unit, w or window))
    return out
