"""Reading composed YAML nodes as plain values with their source positions, each unreadable one reported once."""

from __future__ import annotations

import yaml

from .errors import DiagnosticSink, Pos
from .sourcefile import quote
from .yamlnodes import LimitError, compose

MERGE_TAG = "tag:yaml.org,2002:merge"
SAFE_TAGS = frozenset(yaml.SafeLoader.yaml_constructors) - {None} | {MERGE_TAG}


class _Invalid:
    """The value of a node that could not be read (already reported): checks skip it."""

    def __repr__(self) -> str:
        return "INVALID"


INVALID = _Invalid()


def pos_of(node, path: str) -> Pos:
    m = node.start_mark
    return Pos(path, m.line + 1, m.column + 1)


def _show_tag(tag: str) -> str:
    return "!!" + tag[len("tag:yaml.org,2002:"):] if tag.startswith("tag:yaml.org,2002:") else tag


class NodeReader:
    """Turns composed YAML nodes into plain values, remembering positions."""

    def __init__(self, text: str, path: str, sink: DiagnosticSink):
        self.text, self.path, self.sink = text, path, sink
        self.loader = None
        self.bulk: dict[int, list] = {}  # ids of long number lists read in bulk -> their values
        self.invalid: set[int] = set()  # ids of nodes already reported as unreadable
        self._holds_invalid: dict[int, bool] = {}

    def root(self):
        try:
            node, self.bulk, self.loader = compose(self.text)
        except LimitError as e:
            self.sink.error(Pos(self.path, e.mark.line + 1, e.mark.column + 1), e.code, e.what, why=e.why, fix=e.fix)
            return None
        except yaml.MarkedYAMLError as e:
            mark = e.problem_mark or e.context_mark
            pos = Pos(self.path, mark.line + 1, mark.column + 1) if mark else Pos(self.path)
            what = (e.problem or "invalid YAML").strip()
            ctx = (e.context or "").strip()
            cm = e.context_mark
            if ctx and cm is not None and e.problem_mark is not None and cm.line != e.problem_mark.line:
                ctx += f" that starts at line {cm.line + 1}, column {cm.column + 1}"
            self.sink.error(pos, "E100", f"YAML syntax error: {what}",
                            why=f"the file is not valid YAML ({ctx})" if ctx else "the file is not valid YAML",
                            fix="check indentation (spaces, not tabs), colons after keys and matching brackets/quotes")
            return None
        except yaml.YAMLError as e:
            self.sink.error(Pos(self.path), "E100", f"YAML error: {quote(str(e))}",
                            fix="save the file as UTF-8 text in YAML")
            return None
        if node is not None:
            self._refuse_unsafe_tags(node, set())
        return node

    def _refuse_unsafe_tags(self, node, seen: set[int]) -> None:
        """Report every tag safe loading cannot build (!!python/object, custom tags): never executed."""
        if id(node) in seen:  # an alias: the same node again
            return
        seen.add(id(node))
        if node.tag not in SAFE_TAGS:
            self.sink.error(pos_of(node, self.path), "E100", f"the YAML tag '{_show_tag(node.tag)}' is not allowed",
                            why="diagrams are read with safe loading: tags that build Python objects or run code "
                                "are refused, nothing in a diagram is executed",
                            fix="remove the tag and write a plain value")
            # its value is unusable, but a tagged mapping or list is still read as a structure
            # (a block entry, the wires) so that the mistakes inside it are reported too
            self.invalid.add(id(node))
            if isinstance(node, yaml.MappingNode):
                node.tag = "tag:yaml.org,2002:map"
            elif isinstance(node, yaml.SequenceNode):
                node.tag = "tag:yaml.org,2002:seq"
        if isinstance(node, yaml.MappingNode):
            for k, v in node.value:
                self._refuse_unsafe_tags(k, seen)
                self._refuse_unsafe_tags(v, seen)
        elif isinstance(node, yaml.SequenceNode):
            for v in node.value:
                self._refuse_unsafe_tags(v, seen)

    def value(self, node):
        """The plain value of a node; INVALID when it cannot be built (reported once)."""
        if id(node) in self.invalid or self._contains_invalid(node):
            return INVALID
        try:
            return self.loader.construct_object(node, deep=True)
        except yaml.MarkedYAMLError as e:
            self.sink.error(pos_of(node, self.path), "E100", f"cannot read this value: {e.problem or e.context}",
                            fix="write a plain number, text or list")
            self._mark_invalid(node)
            return INVALID
        except (yaml.YAMLError, ValueError, TypeError) as e:  # e.g. a timestamp out of range
            self.sink.error(pos_of(node, self.path), "E100", f"cannot read this value: {quote(str(e))}",
                            fix="write a plain number, text or list")
            self._mark_invalid(node)
            return INVALID

    def _mark_invalid(self, node) -> None:
        self.invalid.add(id(node))
        self._holds_invalid.clear()

    def _contains_invalid(self, node) -> bool:
        """Whether an invalid node is inside node; each node answered once (aliases share nodes)."""
        if not self.invalid or isinstance(node, yaml.ScalarNode):
            return False
        known = self._holds_invalid.get(id(node))
        if known is None:
            kids = [c for kv in node.value for c in kv] if isinstance(node, yaml.MappingNode) else node.value
            known = any(id(c) in self.invalid or self._contains_invalid(c) for c in kids)
            self._holds_invalid[id(node)] = known
        return known

    def mapping(self, node, what: str) -> list[tuple[str, object, object]] | None:
        """[(key, key_node, value_node)] of a mapping node, reporting duplicates and non-text keys."""
        if not isinstance(node, yaml.MappingNode):
            self.sink.error(pos_of(node, self.path), "E101", f"{what} must be a mapping (key: value lines)",
                            why=f"found {node_kind(node)}",
                            fix=f"write {what} as indented 'key: value' lines")
            return None
        seen: dict[str, Pos] = {}
        out = []
        merged: dict[str, tuple[object, object]] = {}
        for knode, vnode in node.value:
            if not isinstance(knode, yaml.ScalarNode):
                self.sink.error(pos_of(knode, self.path), "E101", f"a key in {what} must be a name",
                                why=f"found {node_kind(knode)} as a key", fix="write 'name: value'")
                continue
            if knode.tag == MERGE_TAG:  # '<<: *base': the entries of base, unless given here
                for mk, mkn, mvn in self._merged(vnode, what):
                    merged.setdefault(mk, (mkn, mvn))
                continue
            key = str(self.value(knode))
            if key in seen:
                self.sink.error(pos_of(knode, self.path), "E108", f"duplicate key '{key}' in {what}",
                                why=f"'{key}' is already defined at line {seen[key].line}",
                                fix="give each entry its own name, or remove one of them")
                continue
            seen[key] = pos_of(knode, self.path)
            out.append((key, knode, vnode))
        out = [(k, kn, vn) for k, (kn, vn) in merged.items() if k not in seen] + out
        return out

    def _merged(self, vnode, what: str):
        """The entries a merge key brings in: one mapping or a list of them (earlier ones win)."""
        nodes = vnode.value if isinstance(vnode, yaml.SequenceNode) else [vnode]
        out = []
        for m in nodes:
            if not isinstance(m, yaml.MappingNode):
                self.sink.error(pos_of(m, self.path), "E101", f"'<<' in {what} must name a mapping (<<: *base)",
                                why=f"found {node_kind(m)}", fix="merge a mapping defined with an anchor: "
                                "'base: &b {...}', then '<<: *b'")
                continue
            out.extend(self.mapping(m, what) or ())
        return out


def node_kind(node) -> str:
    if isinstance(node, yaml.MappingNode):
        return "a mapping"
    if isinstance(node, yaml.SequenceNode):
        return "a list"
    return f"the value '{quote(node.value)}'" if node.value != "" else "nothing"
