"""Every console session in the docs is re-run and its output compared with what the doc shows.

The figures of docs/paper.md, docs/linear.md, docs/analysis.md, docs/sweeps.md and the
README's tour are either output of a command shown in a console block (checked here, see
tests/doc_sessions.py for the matching rules) or read out of the doc's text by a named test
(tests/test_paper.py), so a doc and the code cannot drift apart unnoticed.
"""

from __future__ import annotations

import difflib
import os
import re

import pytest

from doc_sessions import Command, line_matches, output_matches, parse_sessions, run_command

ROOT = os.path.join(os.path.dirname(__file__), "..")
DOCS = ["README.md", "docs/paper.md", "docs/linear.md", "docs/analysis.md", "docs/sweeps.md"]


def read(doc):
    with open(os.path.join(ROOT, doc), encoding="utf-8") as f:
        return f.read()


@pytest.mark.parametrize("doc", DOCS)
def test_every_console_session_prints_what_the_doc_shows(doc, tmp_path, monkeypatch):
    commands = parse_sessions(read(doc), doc)
    os.symlink(os.path.abspath(os.path.join(ROOT, "diagrams")), tmp_path / "diagrams")
    monkeypatch.chdir(tmp_path)
    wrong = []
    for c in commands:
        if c.slow and os.environ.get("GFLOW_DOC_SLOW") != "1":
            continue
        status, lines = run_command(c)
        if status != c.status or not output_matches(c.expected, lines):
            diff = "\n".join(difflib.unified_diff(c.expected, lines, "the doc", "printed", lineterm=""))
            wrong.append(f"{c.where}: $ {c.text}\n  exit {status} (the doc: {c.status})\n{diff}")
    assert not wrong, "\n\n".join(wrong)


@pytest.mark.parametrize("doc", DOCS)
def test_no_gflow_session_escapes_the_check(doc):
    """A `$ gflow` line is only allowed inside a console block, where it is run."""
    text = read(doc)
    for block in re.finditer(r"^```(\w*)[^\n]*\n(.*?)^```", text, re.S | re.M):
        if block.group(1) != "console":  # ```console slow included
            assert not re.search(r"^\$ gflow", block.group(2), re.M), \
                f"{doc}: a '$ gflow' session in a ```{block.group(1)} block is not checked: make it ```console"


def test_numbers_match_to_the_digits_the_doc_shows():
    assert line_matches("settling 0.7765 s", "settling 0.776491 s")
    assert not line_matches("settling 0.7766 s", "settling 0.776491 s")
    assert line_matches("kc 1107", "kc 1107.21")
    assert not line_matches("kc 1108", "kc 1107.21")
    assert line_matches("poles -4.67 +/- 90.17j", "poles   -4.67419 +/- 90.1723j")
    assert not line_matches("poles -4.669 +/- 90.139j", "poles -4.67419 +/- 90.1723j")
    assert line_matches("x 1e4", "x 1e+04") and not line_matches("x 1e4", "x 2e+04")
    assert not line_matches("steps 12", "steps 12 rejected")


def test_ellipses_mask_text_and_lines():
    assert line_matches("done in ... s wall", "done in 0.201 s wall")
    assert output_matches(["a 1", "...", "d 4"], ["a 1", "b 2", "c 3", "d 4"])
    assert output_matches(["a 1", "...", "b 2"], ["a 1", "b 2"])
    assert not output_matches(["a 1", "b 2"], ["a 1", "b 2", "c 3"])
    assert not output_matches(["a 1", "...", "d 5"], ["a 1", "b 2", "d 4"])


def test_sessions_are_parsed_with_continuations_and_exit_status():
    text = "```console\n$ gflow run a.yaml \\\n    --out b.csv\nline 1\n\n$ gflow check x\nbad\n[exit 2]\n```\n"
    a, b = parse_sessions(text, "t.md")
    assert (a.text, a.expected, a.status, a.line) == ("gflow run a.yaml --out b.csv", ["line 1"], 0, 2)
    assert (b.text, b.expected, b.status) == ("gflow check x", ["bad"], 2)
    with pytest.raises(ValueError):
        run_command(Command("t.md", 1, "ls diagrams", []))


# Every figure of these pages (or sections) outside a console block must be read by a pattern
# of the named test modules (doc_sessions.figures), unless it is a given: a parameter of the
# paper's loops, a figure the paper prints (quoted, not computed), or a reference like "eq. 11".
COVERED = {
    "docs/paper.md": (None, ["tests/test_paper.py"]),
    "docs/linear.md": ("## What this shows about the seed paper", ["tests/test_doc_linear.py"]),
}
GIVEN = {  # the paper's plant, gains, compensator, targets, rig data and printed results
    337.5, 8.1, 5994, 6.55, 149.36, 0.022, 1e4, 12, 11, 180, 750, 0.001, 0.0001, 200, 450, 0.25,
    0.776578, 0.116312, 0.025, 37.576, 37.6, 0.0025, 0.0123, 74, 4.05, 77.31, 0.1, 0.01, 10, 100,
    195, 16, 0.7, 150, 0.0075, 0.02, 50, 35, 0.15, 0.6, 90, 0.5, 9600, 1, 2, 0,
}
REFERENCE = re.compile(r"(eq\.|Tables?|section|Figs?\.|Example) [\d.-]+|\d+-bit|\d+ % band|\(\d+ %\)|"
                       r"ch\. \d+|10\^3|\d+ rad/s pair|\"[^\"\n]*\"")  # a "quote" is the paper's words


def uncovered_figures(doc):
    """(line, number) for each number of `doc` that is neither in a console or code block, inline
    code, a given or a reference, nor inside what a pattern of its test modules matches."""
    import ast
    from doc_sessions import NUMBER
    start, modules = COVERED[doc]
    text = read(doc)
    lo = text.index(start) if start else 0
    words = [(m.start(), m.group()) for m in re.finditer(r"\S+", text)]
    flat_at, pos = {}, 0
    for at, word in words:
        for k in range(len(word)):
            flat_at[at + k] = pos + k
        pos += len(word) + 1
    flat = " ".join(w for _, w in words)
    covered = set()
    for module in modules:
        for node in ast.walk(ast.parse(read(module))):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and "NUM" in node.value:
                parts = [p.replace("NUM", NUMBER) for p in node.value.split(".*")]
                m = re.search("(.*)".join(parts), flat)
                if m:  # what the pattern spells out is covered; its ".*" gaps are not
                    span = set(range(m.start(), m.end()))
                    for g in range(1, len(parts)):
                        span -= set(range(m.start(g), m.end(g)))
                    covered |= span
    hidden = set()
    for m in re.finditer(r"^```.*?^```|`[^`\n]+`", text, re.S | re.M):
        hidden |= set(range(m.start(), m.end()))
    for m in REFERENCE.finditer(text):
        hidden |= set(range(m.start(), m.end()))
    found = []
    for m in re.finditer(rf"(?<![\w.]){NUMBER}j?(?![\w])", text[lo:]):
        at = lo + m.start()
        if at in hidden or flat_at[at] in covered or abs(float(m.group().rstrip("j"))) in GIVEN:
            continue
        found.append((text.count("\n", 0, at) + 1, m.group()))
    return found


@pytest.mark.parametrize("doc", sorted(COVERED))
def test_every_figure_is_checked_by_a_test_or_a_session(doc):
    missing = uncovered_figures(doc)
    assert not missing, f"{doc}: figures no test reads (print them in a console block, or read them " \
        "with doc_sessions.figures in " + ", ".join(COVERED[doc][1]) + "): " + \
        ", ".join(f"line {line}: {n}" for line, n in missing)
