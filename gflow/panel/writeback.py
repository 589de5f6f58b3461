"""A diagram file with new parameter values written into its text: comments, order and layout kept.

`with_values(text, path, {"pid.kp": 8.0})` replaces the value after `kp:` in block pid's
entry (flow `{...}` or indented lines), or adds `kp: 8.0` to the entry when it is not
written there. A parameter of a block inside a subsystem (`ctrl/pid.kp`) lives in another
file: it is written as a comment naming the --set that gives it.
"""

from __future__ import annotations

import yaml

from ..loader import DiagramLoader


def number_text(v: float) -> str:
    """The shortest text of v to 6 significant digits, always read back as a float."""
    s = f"{float(v):.6g}"
    return s if any(c in s for c in ".en") else s + ".0"


def _find(mapping, key: str):
    for kn, vn in mapping.value:
        if isinstance(kn, yaml.ScalarNode) and kn.value == key:
            return kn, vn
    return None


def _edits(text: str, root, values: dict) -> tuple[list[tuple[int, int, str]], list[str]]:
    """(start, end, replacement) edits of the text, and the --set lines of what cannot be edited."""
    edits, notes = [], []
    blocks = _find(root, "blocks") if isinstance(root, yaml.MappingNode) else None
    for key, v in values.items():
        block, _, param = key.rpartition(".")
        entry = _find(blocks[1], block) if blocks and isinstance(blocks[1], yaml.MappingNode) and "/" not in block \
            else None
        if entry is None or not isinstance(entry[1], yaml.MappingNode):
            notes.append(f"--set {key}={number_text(v)}")
            continue
        node = entry[1]
        found = _find(node, param)
        if found is not None:
            vn = found[1]
            edits.append((vn.start_mark.index, vn.end_mark.index, number_text(v)))
        elif node.flow_style:
            close = text.rindex("}", 0, node.end_mark.index)
            edits.append((close, close, f", {param}: {number_text(v)}"))
        else:
            last = node.value[-1][1]
            indent = " " * node.value[0][0].start_mark.column
            edits.append((last.end_mark.index, last.end_mark.index, f"\n{indent}{param}: {number_text(v)}"))
    return edits, notes


def with_values(text: str, path: str, values: dict) -> str:
    """The diagram text with each `block.param` of values set; see the module docstring."""
    root = yaml.compose(text, Loader=DiagramLoader)
    edits, notes = _edits(text, root, values)
    for start, end, new in sorted(edits, reverse=True):
        text = text[:start] + new + text[end:]
    if notes:
        text = text.rstrip("\n") + "\n# set from the panel, in subsystems' files: " + " ".join(notes) + "\n"
    return text
