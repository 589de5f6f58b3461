"""The JSON Schema (draft 2020-12) of the diagram format, generated from the declarations: `gflow schema`.

The committed copy is schema/gflow-diagram.schema.json; every example diagram names it on its
first line (`# yaml-language-server: $schema=...`), so an editor with a YAML language server
completes and checks diagrams as they are typed (docs/format.md, Editors). What it knows comes
from the declarations the checker uses: the sections (gflow.loader.TOP_KEYS), the settings
(gflow.settings.SimSettings, the solvers of gflow.solvers.SOLVERS), each block type's
parameters (types, units, defaults, ranges, choices, docs: gflow.block.Param), the devices'
keys and the panel's. It checks a file's shape only; what needs the diagram as a whole (that a
wire's block exists and has that port, algebraic loops, the files a subsystem names, the size
limits) stays `gflow check`'s. A value gflow reads from text (PyYAML reads `1e-4` as text, and
gflow converts it where a number is declared) is accepted as number text. The keywords are
draft-07's where their meaning is the same (no `$ref` beside keywords that matter, no
`unevaluated*`), so editors whose validators stop at draft-07 find the same mistakes.
"""

from __future__ import annotations

import inspect
import json
import math
import sys
from dataclasses import MISSING, fields
from typing import Any

from . import settings
from .block import Block, Param
from .blockdoc import SUBSYSTEM_TEXT, _md_port, _port_note, _timing_text
from .loader import ARROW_RE, FORMAT_VERSION, LOG_REF_RE, NAME_RE, REF_RE, TOP_KEYS
from .params import (BoolType, ComplexVectorType, FloatType, IntType, MatrixType, Optional, ParamType, StrType,
                     VectorType)
from .solvers import SOLVERS

DRAFT = "https://json-schema.org/draft/2020-12/schema"
SCHEMA_FILE = "schema/gflow-diagram.schema.json"   # the committed copy, relative to the repository
FLOAT_MAX = sys.float_info.max
# number text as gflow.params.to_float reads it (tests/test_schema.py holds the two together)
NUMBER_TEXT = r"^\s*[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?\s*$"
INFINITY_TEXT = r"^\s*[-+]?([iI][nN][fF]|[iI][nN][fF][iI][nN][iI][tT][yY])\s*$"
NONE_TEXT = r"^\s*([nN][oO][nN][eE]|[nN][uU][lL][lL])\s*$"
NOT_NAN = {"$ref": "#/$defs/notNaN"}
BLOCK = {"$ref": "#/$defs/block"}
ANY_TEXT = {"type": ["string", "number", "boolean", "null"]}  # read as text (a name, a label)

# the simulation settings' meaning; a setting added to SimSettings without an entry here still
# gets its type and default from the dataclass (and doc, unit, choices from its field's metadata)
SETTING_DOCS = {
    "stop": ("s", "end of the run"),
    "start": ("s", "start of the run"),
    "solver": ("", "the integration method (docs/format.md, the solvers table)"),
    "step": ("s", "fixed-step solvers: the step; adaptive ones: the first step (null: automatic)"),
    "min_step": ("s", "adaptive solvers only: the smallest step (null: 1e-12 of the span)"),
    "max_step": ("s", "adaptive solvers only: the largest step (null: a 50th of the span)"),
    "rtol": ("", "adaptive solvers only: relative tolerance of the local error"),
    "atol": ("", "adaptive solvers only: absolute tolerance of the local error"),
    "output_step": ("s", "the logging grid (null: the step)"),
}
SIGNED_SETTINGS = ("start",)  # the numbers of `simulation:` are > 0 but these (gflow.settings._check_entries)
DEVICE_DOCS = {
    "protocol": "linx (a LINX board: stock LINX or gflow's firmware) or serial (text lines)",
    "port": "a device path or a pyserial URL (socket://127.0.0.1:5555 for the virtual Nano); "
            "--device NAME=URL overrides it",
    "baud": "linx: the rate to switch the board to (default its maximum); serial: the line's rate",
    "timeout": "seconds to wait for an answer to one request",
    "retries": "how often a request is sent again",
    "boot_wait": "seconds to wait for the board's bootloader after opening (default 2 for a device path, "
                 "0 for a URL)",
    "custom_command": "linx: use gflow's 0xFC00 exchange where the board has it",
    "on_host_silent": "--target deployed: what the board does when its host falls silent: keep (regulate on, "
                      "the default) or stop (every output 0)",
    "host_timeout": "--target deployed, on_host_silent: stop: seconds without a frame from the host before "
                    "the board stops (0.01 to 60, default 0.5)",
    "doc": "notes on the device",
}


def _anchored(pattern: str) -> str:
    return f"^(?:{pattern})$"


def _text(pattern: str, what: str) -> dict:
    return {"type": "string", "pattern": pattern, "description": what}


# --- parameter types --------------------------------------------------------------------

def _range(decl: Param | None) -> dict:
    if decl is None:
        return {}
    out = {}
    for bound, key in ((decl.gt, "exclusiveMinimum"), (decl.ge, "minimum"), (decl.lt, "exclusiveMaximum"),
                       (decl.le, "maximum")):
        if bound is not None:
            out[key] = bound
    return out


def _number(decl: Param | None, *, finite: bool = True, integer: bool = False) -> list[dict]:
    """The branches of a number: a JSON number in range (not NaN; finite unless a limit), or number text."""
    num: dict[str, Any] = {"type": "integer" if integer else "number"}
    bounds = _range(decl)
    if finite and not integer:  # a float past these is inf: 1e400, a 400-digit integer
        if not {"minimum", "exclusiveMinimum"} & bounds.keys():
            num["minimum"] = -FLOAT_MAX
        if not {"maximum", "exclusiveMaximum"} & bounds.keys():
            num["maximum"] = FLOAT_MAX
    num.update(bounds)
    if not integer:
        num["allOf"] = [NOT_NAN]
    branches = [num, {"$ref": "#/$defs/numberText"}]
    if not finite:
        branches.append({"$ref": "#/$defs/infinityText"})
    if decl is not None and decl.choices is not None:
        branches[0] = {"enum": list(decl.choices)}
    return branches


def _any_of(branches: list[dict]) -> dict:
    return branches[0] if len(branches) == 1 else {"anyOf": branches}


def type_schema(t: ParamType, decl: Param | None = None) -> dict:
    """What a value of type t (with decl's checks) may be written as; {} for a type this module does not know."""
    if isinstance(t, Optional):
        inner = type_schema(t.inner, decl)
        return {"anyOf": [{"type": "null"}, {"$ref": "#/$defs/noneText"}]
                + inner.get("anyOf", [inner] if inner else [{}])}
    if isinstance(t, BoolType):
        return {"type": "boolean"}
    if isinstance(t, FloatType):
        return _any_of(_number(decl, finite=t.finite))
    if isinstance(t, IntType):
        return _any_of(_number(decl, integer=True))
    if isinstance(t, StrType):
        if decl is not None and decl.choices is not None:
            return {"enum": list(decl.choices)}
        if decl is not None and decl.pattern is not None:
            return {"type": "string", "pattern": _anchored(decl.pattern)}
        return {"type": ["string", "number"]}
    if isinstance(t, (VectorType, ComplexVectorType)):
        item = _any_of(_number(decl) + ([{"type": "string"}] if isinstance(t, ComplexVectorType) else []))
        array = {"type": "array", "items": item}
        min_len = decl.min_len if decl is not None else None
        if min_len:
            array["minItems"] = min_len
        return {"anyOf": [array] + ([item] if not min_len or min_len <= 1 else [])}
    if isinstance(t, MatrixType):
        item = _any_of(_number(decl))
        return {"anyOf": [item, {"type": "array", "items": item},
                          {"type": "array", "items": {"type": "array", "items": item}}]}
    return {}


def _json_value(v: Any) -> Any:
    """A declared default as it is written in a diagram (JSON has no inf: written as text)."""
    if isinstance(v, (list, tuple)):
        return [_json_value(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    if hasattr(v, "tolist"):
        return _json_value(v.tolist())
    if isinstance(v, complex):
        return str(v)
    return v


def _default_text(decl: Param) -> str:
    if decl.required:
        return "required"
    return "none" if decl.default is None else decl.type.show(decl.type.convert(decl.default))


def param_schema(decl: Param) -> dict:
    """One parameter: its type's schema, its doc, unit, constraint and default as descriptions."""
    out = dict(type_schema(decl.type, decl))
    unit = f" [{decl.unit}]" if decl.unit else ""
    cons = decl.constraint_text()
    default = _default_text(decl)
    out["description"] = (f"{decl.doc} ({decl.type.name}{unit}" + (f"; {cons}" if cons else "")
                          + f"; default {default})").strip()
    out["markdownDescription"] = (f"**{decl.type.name}**" + (f" ({decl.unit})" if decl.unit else "")
                                  + f", default `{default}`" + (f", {cons}" if cons else "") + f": {decl.doc}")
    if not decl.required:
        out["default"] = _json_value(decl.default)
    return out


# --- blocks -----------------------------------------------------------------------------

def block_markdown(cls: type[Block]) -> str:
    """A block type's doc, ports and timing, as docs/blocks.md writes them (for hovers and completion)."""
    lines = [f"**{cls.type_name}** ({cls.family}): " + inspect.cleandoc(cls.__doc__ or ""), ""]
    for group, ports in (("inputs", cls.inputs), ("outputs", cls.outputs)):
        if not ports:
            lines.append(f"- {group}: " + (SUBSYSTEM_TEXT[group] if cls.type_name == "subsystem" else "none"))
        else:
            lines.append(f"- {group}{_port_note(cls, group)}: " + "; ".join(_md_port(p) for p in ports))
    lines.append(f"- timing: {_timing_text(cls)}")
    return "\n".join(lines)


def block_type_schema(cls: type[Block]) -> dict:
    """The entry of a block of type cls: `type`, its parameters, `hardware`, `doc`; nothing else."""
    props: dict[str, Any] = {
        "type": {"const": cls.type_name},
        "hardware": dict(BLOCK, description="the block used instead under --target hardware (the same ports)"),
        "doc": {"description": "notes on this block"}}
    for decl in cls.params:
        props[decl.name] = param_schema(decl)
    return {"type": "object", "title": cls.type_name, "description": cls.summary(),
            "markdownDescription": block_markdown(cls), "properties": props,
            "required": ["type"] + [d.name for d in cls.params if d.required],
            "additionalProperties": False}


def _snippet(cls: type[Block]) -> dict:
    body: dict[str, Any] = {"type": cls.type_name}
    for i, decl in enumerate((d for d in cls.params if d.required), start=1):
        body[decl.name] = f"${{{i}:{decl.name}}}"
    return {"label": cls.type_name, "description": cls.summary(), "body": body}


def block_schema(reg: dict) -> dict:
    """Any block entry: `type` one of the registry's, then that type's entry (if/then, one branch a type)."""
    types = sorted(reg)
    return {
        "type": "object",
        "description": "a block: `type` and that type's parameters (`gflow blocks TYPE`)",
        "properties": {"type": {"enum": types, "description": "the block type ('gflow blocks' lists them)",
                                "enumDescriptions": [reg[t].summary() for t in types],
                                "markdownEnumDescriptions": [block_markdown(reg[t]) for t in types]}},
        "required": ["type"],
        "allOf": [{"if": {"properties": {"type": {"const": t}}, "required": ["type"]},
                   "then": {"$ref": f"#/$defs/block.{t}"}} for t in types],
        "defaultSnippets": [_snippet(reg[t]) for t in types]}


# --- sections ---------------------------------------------------------------------------

def _setting_choices(f, meta: dict) -> tuple | None:
    """A text setting's choices: its field's metadata["choices"], or the settings module's constant of
    its name in capitals (ALGEBRAIC_LOOPS for algebraic_loops) when that is a tuple of text."""
    found = meta.get("choices") or getattr(settings, f.name.upper(), None)
    ok = isinstance(found, (tuple, list)) and found and all(isinstance(c, str) for c in found)
    return tuple(found) if ok else None


def _setting_schema(f) -> dict:
    meta = dict(getattr(f, "metadata", None) or {})
    unit, doc = SETTING_DOCS.get(f.name, (meta.get("unit", ""), meta.get("doc", f"the setting '{f.name}'")))
    kind = str(f.type)
    if f.name == "solver":
        out = {"enum": list(SOLVERS), "enumDescriptions": [getattr(t, "doc", "") for t in SOLVERS.values()]}
    elif _setting_choices(f, meta):
        out = {"enum": list(_setting_choices(f, meta))}
    elif "float" in kind or "int" in kind:
        positive = Param(f.name, FloatType(), gt=None if f.name in SIGNED_SETTINGS else 0)
        out = _any_of(_number(positive, integer="float" not in kind))
    elif "bool" in kind:
        out = {"type": "boolean"}
    elif "str" in kind:
        out = {"type": "string"}
    else:
        out = {}
    if "None" in kind:
        out = {"anyOf": [{"type": "null"}] + out.get("anyOf", [out])}
    default = None if f.default is MISSING else f.default
    shown = f"{default:g}" if isinstance(default, float) else default
    out["description"] = doc + (f" [{unit}]" if unit else "") + (f" (default {shown})" if default is not None else "")
    if f.default is not MISSING:
        out["default"] = _json_value(f.default)
    return out


def simulation_schema() -> dict:
    """`simulation:`: every field of SimSettings; the adaptive-only settings refused with a fixed-step solver."""
    fixed = [n for n, t in SOLVERS.items() if not t.adaptive]
    return {"type": "object", "description": "solver settings (docs/format.md, simulation)",
            "properties": {f.name: _setting_schema(f) for f in fields(settings.SimSettings)},
            "additionalProperties": False,
            "if": {"properties": {"solver": {"enum": fixed}}, "required": ["solver"]},
            "then": {"properties": {k: {"not": {}, "description": f"'{k}' applies to adaptive solvers only"}
                                    for k in settings.ADAPTIVE_ONLY}}}


def devices_schema() -> dict:
    from .hardware.device_config import DEVICE_KEYS, LINX_BAUDS, ON_HOST_SILENT, PROTOCOLS
    positive, whole = Param("", FloatType(), gt=0), Param("", IntType(), ge=0)
    kinds = {"protocol": {"enum": list(PROTOCOLS), "default": PROTOCOLS[0]},
             "port": {"type": "string", "minLength": 1},
             "baud": _any_of(_number(Param("", IntType(), gt=0), integer=True)),
             "timeout": _any_of(_number(positive)), "retries": _any_of(_number(whole, integer=True)),
             "boot_wait": _any_of(_number(Param("", FloatType(), ge=0))),
             "custom_command": {"type": "boolean", "default": True},
             "on_host_silent": {"enum": list(ON_HOST_SILENT), "default": ON_HOST_SILENT[0]},
             "host_timeout": _any_of(_number(Param("", FloatType(), ge=0.01, le=60))), "doc": {}}
    props = {k: dict(kinds.get(k, {}), description=DEVICE_DOCS.get(k, f"the device's '{k}'")) for k in DEVICE_KEYS}
    device = {"type": "object", "description": "a board the hardware blocks talk to (docs/hardware.md)",
              "properties": props, "additionalProperties": False,
              "if": {"properties": {"protocol": {"const": PROTOCOLS[0]}}},
              "then": {"properties": {"baud": {"enum": list(LINX_BAUDS),
                                               "description": "the rates a LINX board takes"}}}}
    return {"type": "object", "description": "the hardware the diagram's hardware blocks talk to",
            "additionalProperties": device}


def panel_schema() -> dict:
    from .panel.spec import CONTROL_KEYS, DEFAULT_WINDOW_S, PANEL_KEYS, SCOPE_KEYS
    name = NAME_RE.pattern
    window = dict(_any_of(_number(Param("", FloatType(), gt=0))), description="the scopes' time window [s]")
    param = _text(f"^{name}(/{name})*\\.{name}$", "a block's parameter, BLOCK.PARAM (ctrl/pid.kp inside a subsystem)")
    control_kinds = {
        "param": param,
        "range": {"type": "array", "items": _any_of(_number(None)), "minItems": 2, "maxItems": 2,
                  "description": "[low, high], holding the diagram's value"},
        "step": dict(_any_of(_number(Param("", FloatType(), gt=0))), description="the control's step"),
        "label": dict(ANY_TEXT, description="the control's label (default BLOCK.PARAM)")}
    control = {"type": "object", "properties": {k: control_kinds.get(k, {}) for k in CONTROL_KEYS},
               "required": ["param"], "additionalProperties": False}
    signal = _signal_schema()
    scope_kinds = {
        "signals": {"anyOf": [{"type": "array", "items": signal}, signal],
                    "description": "logged signals of one unit"},
        "title": dict(ANY_TEXT, description="the scope's title (default its signals)"),
        "window": window}
    scope = {"type": "object", "properties": {k: scope_kinds.get(k, {}) for k in SCOPE_KEYS},
             "required": ["signals"], "additionalProperties": False}
    kinds = {"window": dict(window, default=DEFAULT_WINDOW_S),
             "controls": {"type": "array", "items": {"anyOf": [param, control]},
                          "description": "controls bound to parameters (default: the controllers' and set points')"},
             "scopes": {"type": "array", "items": scope, "description": "strip charts (default: one per unit)"}}
    return {"type": "object", "description": "the live front panel of `gflow panel` (docs/panel.md)",
            "properties": {k: kinds.get(k, {}) for k in PANEL_KEYS}, "additionalProperties": False}


def _signal_schema() -> dict:
    return _text(rf"^\s*{LOG_REF_RE.pattern}\s*$", "a signal, BLOCK.PORT (rig/beam.y inside a subsystem)")


def wire_pattern() -> str:
    """A wire's text: `src.port -> dst.port[, dst.port...]`, ports optional (gflow.loader reads it so)."""
    ref, arrow = REF_RE.pattern, ARROW_RE.pattern
    return rf"^\s*{ref}{arrow}{ref}(\s*,\s*{ref})*\s*$"


def section_schemas() -> dict[str, dict]:
    signal = _signal_schema()
    return {
        "gflow": {"const": FORMAT_VERSION, "description": f"the format version: {FORMAT_VERSION}"},
        "name": dict(ANY_TEXT, description="the diagram's name (default: the file name)"),
        "description": dict(ANY_TEXT, description="what the diagram is"),
        "doc": {"description": "notes"},
        "simulation": simulation_schema(),
        "blocks": {"type": "object", "description": "name -> block entry",
                   "propertyNames": {"pattern": _anchored(NAME_RE.pattern)}, "additionalProperties": BLOCK},
        "wires": {"type": "array", "description": "src.port -> dst.port", "items": {
            "type": "string", "pattern": wire_pattern(), "examples": ["ref.y -> err.u1", "err -> pid"],
            "description": "src.port -> dst.port (or src -> a.u, b.u); a port may be dropped on a block "
                           "with one port on that side"}},
        "log": {"anyOf": [{"const": "all"}, signal, {"type": "array", "items": signal}],
                "description": "the signals recorded (default: every block output)"},
        "units": {"type": "object", "description": "unit labels of signals, for CSV headers and plots",
                  "propertyNames": {"pattern": _anchored(LOG_REF_RE.pattern)},
                  "additionalProperties": {"type": "string"}},
        "devices": devices_schema(),
        "panel": panel_schema(),
    }


def diagram_schema(reg: dict | None = None) -> dict:
    """The whole schema: the sections, any block, and one definition per block type."""
    if reg is None:
        from .library import load_library
        reg = load_library()
    known = section_schemas()
    defs: dict[str, Any] = {
        "block": block_schema(reg),
        "notNaN": {"description": "a number that is not NaN (>= 0 or <= 0)",
                   "anyOf": [{"not": {"exclusiveMaximum": 0}}, {"not": {"exclusiveMinimum": 0}}]},
        "numberText": _text(NUMBER_TEXT, "a number written as text (gflow reads 1e-4 so)"),
        "infinityText": _text(INFINITY_TEXT, "inf or -inf: no limit"),
        "noneText": _text(NONE_TEXT, "none: not given")}
    defs.update({f"block.{t}": block_type_schema(reg[t]) for t in sorted(reg)})
    return {"$schema": DRAFT, "title": "gflow diagram",
            "description": f"A gflow block diagram, format version {FORMAT_VERSION} (docs/format.md). "
                           "Generated by `gflow schema` from the block declarations.",
            "type": "object",
            "properties": {k: known.get(k, {"description": f"the '{k}' section"}) for k in TOP_KEYS},
            "required": ["gflow", "blocks"], "additionalProperties": False, "$defs": defs}


def schema_text(reg: dict | None = None) -> str:
    """The schema as the committed file holds it: sorted keys are not used (the order reads as the format)."""
    return json.dumps(diagram_schema(reg), indent=2, ensure_ascii=False, allow_nan=False) + "\n"


if __name__ == "__main__":
    sys.stdout.write(schema_text())
