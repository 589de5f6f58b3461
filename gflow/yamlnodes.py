"""YAML text -> one document's nodes with their source marks, within stated limits.

    root, bulk, loader = compose(text)   # LimitError or yaml.YAMLError on a bad document

The events come from libyaml where PyYAML has it (yaml.CSafeLoader's parser), else from the
pure-Python parser; the nodes are composed here, without recursion, so a document is refused
at the mark where it passes a limit: MAX_DEPTH levels of nesting, MAX_VALUES values with its
aliases expanded (an alias counts the whole node it repeats: "billion laughs" is refused at
the alias that passes the limit, without being built). Long flow lists of plain numbers
(`num: [1.0, 2.5, ...]`, at least BULK_MIN_ITEMS) are read in bulk: their numbers are
converted as YAML 1.1 would (ints, floats with a '.', and text such as 1e-4) without a node
each; `bulk` maps such a list's node to its values.
"""

from __future__ import annotations

import re

import numpy as np
import yaml
from yaml.events import (AliasEvent, MappingEndEvent, MappingStartEvent, ScalarEvent, SequenceEndEvent,
                         SequenceStartEvent, StreamEndEvent)
from yaml.nodes import MappingNode, ScalarNode, SequenceNode

MAX_DEPTH = 64             # nesting levels of lists and mappings
MAX_VALUES = 4_000_000     # values (each scalar, list and mapping) with aliases expanded
BULK_MIN_ITEMS = 64        # a flow list of at least this many plain numbers is read in bulk
PY_MESSAGE_CHARS = 2**20   # a syntax error in text up to this size is described by the Python parser

BOOL_TAG = "tag:yaml.org,2002:bool"
_MARKER = "\ue000"  # a private-use character: a bulk list's place holder in the text given to the parser


class DiagramLoader(yaml.SafeLoader):
    """PyYAML's SafeLoader with YAML 1.2's booleans: only true and false.

    YAML 1.1 also reads on, off, yes, no, y and n as booleans, so a block named `on` or `off`
    (a heater's two levels) would silently become True and False; here they stay names.
    """


DiagramLoader.yaml_implicit_resolvers = {
    first: [(tag, rx) for tag, rx in resolvers if tag != BOOL_TAG]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()}
DiagramLoader.add_implicit_resolver(BOOL_TAG, re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"), list("tTfF"))

if getattr(yaml, "__with_libyaml__", False):
    class CDiagramLoader(yaml.CSafeLoader):
        """DiagramLoader's resolution and construction over libyaml's parser."""

    CDiagramLoader.yaml_implicit_resolvers = DiagramLoader.yaml_implicit_resolvers
else:  # pragma: no cover - PyYAML built without libyaml
    CDiagramLoader = None


class LimitError(Exception):
    """A document past a limit, or with an alias to the node that contains it; mark: where."""

    def __init__(self, mark, code: str, what: str, why: str, fix: str):
        super().__init__(what)
        self.mark, self.code, self.what, self.why, self.fix = mark, code, what, why, fix


class _BulkMismatch(Exception):
    """A place holder did not come back as a list of its own (it was inside a string): read without bulk."""


def compose(text: str):
    """(root node or None, {id(list node): values}, loader whose constructor builds the nodes' values)."""
    if _MARKER not in text:
        fast, lists = _bulk_text(text)
        if lists:
            try:  # a syntax error is the same in both texts: the lists hold numbers only, positions are kept
                return _compose(fast, lists)
            except _BulkMismatch:
                pass
    return _compose(text, {})


def _too_deep(mark) -> "LimitError":
    return LimitError(mark, "E142", f"lists and mappings nested more than {MAX_DEPTH} deep",
                      why=f"gflow reads at most {MAX_DEPTH} levels of nesting (docs/format.md, Limits)",
                      fix="flatten the value; a diagram needs a few levels")


def _compose(text: str, lists: dict):
    loader = (CDiagramLoader or DiagramLoader)(text)
    try:
        root, bulk = _Composer(loader, lists).document()
    except yaml.MarkedYAMLError as e:
        if "maximum nesting depth" in str(e.problem or ""):
            # PyYAML from 6.0.5 stops its scanner at a depth of its own, ahead of the composer: the
            # same limit, met earlier (an unclosed '[[[...' is scanned before a node is composed)
            raise _too_deep(e.problem_mark) from None
        if loader.__class__ is DiagramLoader or len(text) > PY_MESSAGE_CHARS:
            raise
        py = DiagramLoader(text)  # the pure-Python parser names the character it found: use its words
        try:
            _Composer(py, {}).document()
        except yaml.MarkedYAMLError as e2:
            raise e2 from None
        except LimitError:
            pass
        raise e
    for node, values in bulk.items():
        loader.constructed_objects[node] = values  # construct_object returns the values as is
    return root, {id(n): v for n, v in bulk.items()}, loader


class _Composer:
    """yaml.composer.Composer's document composition, iterative, with the limits counted as it goes."""

    def __init__(self, loader, lists: dict):
        self.loader, self.lists = loader, lists
        self.anchors: dict[str, object] = {}
        self.sizes: dict[int, int] = {}  # id(node) -> expanded size, once the node is complete
        self.count = 0                   # values so far, aliases expanded
        self.bulk: dict[object, list] = {}

    def document(self):
        ld = self.loader
        ld.get_event()  # stream start
        if ld.check_event(StreamEndEvent):
            ld.get_event()
            return None, {}
        doc = ld.get_event()  # document start
        root = self._nodes()
        ld.get_event()  # document end
        if not ld.check_event(StreamEndEvent):
            ev = ld.get_event()
            raise yaml.composer.ComposerError("expected a single document in the stream", doc.start_mark,
                                              "but found another document", ev.start_mark)
        ld.get_event()
        if self.lists and isinstance(root, ScalarNode) and _MARKER in root.value:
            raise _BulkMismatch
        return root, self.bulk

    def _add(self, n: int, mark) -> None:
        self.count += n
        if self.count > MAX_VALUES:
            raise LimitError(mark, "E143", f"the document holds more than {MAX_VALUES:,} values",
                             why="aliases (*name) repeat what their anchor (&name) defines, and count as often "
                                 f"as they repeat it; gflow reads at most {MAX_VALUES:,} values "
                                 "(docs/format.md, Limits)",
                             fix="write the values out, or repeat smaller parts")

    def _anchor(self, event, node) -> None:
        if event.anchor is None:
            return
        if event.anchor in self.anchors:
            raise yaml.composer.ComposerError(f"found duplicate anchor {event.anchor!r}; first occurrence",
                                              self.anchors[event.anchor].start_mark, "second occurrence",
                                              event.start_mark)
        self.anchors[event.anchor] = node

    def _nodes(self):
        ld = self.loader
        stack: list[list] = []  # [node, count at its start, pending mapping key]
        while True:
            ev = ld.get_event()
            if isinstance(ev, (SequenceEndEvent, MappingEndEvent)):
                node, start, _ = stack.pop()
                node.end_mark = ev.end_mark
                self.sizes[id(node)] = self.count - start
                self._check_bulk(node)
            elif isinstance(ev, AliasEvent):
                node = self.anchors.get(ev.anchor)
                if node is None:
                    raise yaml.composer.ComposerError(None, None, f"found undefined alias {ev.anchor!r}",
                                                      ev.start_mark)
                size = self.sizes.get(id(node))
                if size is None:
                    raise LimitError(ev.start_mark, "E143", f"the alias *{ev.anchor} is inside the node it repeats",
                                     why="it would repeat itself without end",
                                     fix=f"point *{ev.anchor} at a value defined before it and outside it")
                self._add(size, ev.start_mark)
            elif isinstance(ev, ScalarEvent):
                tag = ev.tag
                if tag is None or tag == "!":
                    tag = ld.resolve(ScalarNode, ev.value, ev.implicit)
                node = ScalarNode(tag, ev.value, ev.start_mark, ev.end_mark, style=ev.style)
                self._anchor(ev, node)
                self._add(1, ev.start_mark)
            else:
                kind = SequenceNode if isinstance(ev, SequenceStartEvent) else MappingNode
                if len(stack) >= MAX_DEPTH:
                    raise _too_deep(ev.start_mark)
                tag = ev.tag
                if tag is None or tag == "!":
                    tag = ld.resolve(kind, None, ev.implicit)
                node = kind(tag, [], ev.start_mark, None, flow_style=ev.flow_style)
                self._anchor(ev, node)
                self._add(1, ev.start_mark)
                stack.append([node, self.count - 1, None])
                continue
            if not stack:
                return node
            top = stack[-1]
            if isinstance(top[0], SequenceNode):
                top[0].value.append(node)
            elif top[2] is None:
                top[2] = node
            else:
                top[0].value.append((top[2], node))
                top[2] = None

    def _check_bulk(self, node) -> None:
        """A place holder's list: its values; a place holder anywhere else: read again without bulk."""
        if not self.lists:
            return
        if isinstance(node, SequenceNode) and len(node.value) == 1 and isinstance(node.value[0], ScalarNode):
            item = node.value[0]
            values = self.lists.pop(item.value, None) if not item.style else None
            if values is not None:
                self.bulk[node] = values
                self._add(len(values) - 1, node.start_mark)
                self.sizes[id(node)] += len(values) - 1
                return
        items = node.value if isinstance(node, SequenceNode) else [c for kv in node.value for c in kv]
        if any(isinstance(c, ScalarNode) and _MARKER in c.value for c in items):
            raise _BulkMismatch


# YAML 1.1's plain numbers of the simplest forms; anything else in a list (0x1F, 1_000, .inf) reads it as usual
_TOKEN = r"[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][-+]?[0-9]+)?"
_WS = r"[ \t\r\n]*"
BULK_RE = re.compile(r"\[(?:" + _WS + _TOKEN + _WS + r",){%d,}+" % (BULK_MIN_ITEMS - 1)
                     + _WS + r"(?:" + _TOKEN + _WS + r")?\]")
_INT_RE = re.compile(r"[-+]?(?:0|[1-9][0-9]{0,299})")
_FLOAT_RE = re.compile(r"[-+]?[0-9]+\.[0-9]*(?:[eE][-+][0-9]+)?|\.[0-9]+(?:[eE][-+][0-9]+)?")
_OCTAL_RE = re.compile(r"[-+]?0[0-9]+")
_EXP_UNSIGNED_RE = re.compile(r"[eE][0-9]")
_SIGNED_DOT_RE = re.compile(r"[-+]\.")
_NOT_NEWLINE_RE = re.compile(r"[^\r\n]+")


def _bulk_text(text: str) -> tuple[str, dict]:
    """text with each long flow list of plain numbers replaced by a place holder of the same extent."""
    lists: dict[str, list] = {}
    parts = []
    last = 0
    for m in BULK_RE.finditer(text):
        inner = text[m.start() + 1:m.end() - 1]
        values = _numbers(inner)
        if values is None:
            continue
        token = f"{_MARKER}{len(lists)}"
        lead = len(inner) - len(inner.lstrip(" \t\r\n"))
        line_end = min((i for i in (inner.find("\n", lead), inner.find("\r", lead)) if i >= 0), default=len(inner))
        if line_end - lead < len(token):
            continue  # no room on the first line: read it as usual
        filler = _NOT_NEWLINE_RE.sub(lambda b: " " * len(b.group()), inner)
        parts += [text[last:m.start() + 1], filler[:lead], token, filler[lead + len(token):], "]"]
        last = m.end()
        lists[token] = values
    if not lists:
        return text, {}
    parts.append(text[last:])
    return "".join(parts), lists


def _numbers(inner: str) -> list | None:
    """The values YAML 1.1 gives the plain scalars of a flow list, or None for a form not read in bulk.

    inner holds BULK_RE's tokens only: each a YAML float when it has a '.', no unsigned exponent
    and no sign before a leading '.'; lists of those alone are parsed by numpy at C speed.
    """
    n = inner.count(",") + (1 if inner.rstrip(" \t\r\n")[-1:] != "," else 0)
    if inner.count(".") == n and _EXP_UNSIGNED_RE.search(inner) is None and _SIGNED_DOT_RE.search(inner) is None:
        values = np.fromstring(inner, dtype=float, sep=",")
        return values.tolist() if values.size == n else None
    tokens = inner.split(",")
    if not tokens[-1].strip():
        tokens.pop()  # a trailing comma
    out: list = []
    for t in (t.strip() for t in tokens):
        if _INT_RE.fullmatch(t):
            out.append(int(t))
        elif _FLOAT_RE.fullmatch(t):
            out.append(float(t))
        elif _OCTAL_RE.fullmatch(t) or len(t) > 300:
            return None
        else:
            out.append(t)  # text to YAML 1.1 (1e-4, 1.5e3, -.5): a parameter's type may still read it
    return out
