"""Console sessions shown in the docs: parsing them, running their commands, matching the output.

A session is a fenced block that opens with three backquotes and `console`. Each command
line starts with `$ gflow ...` (a trailing backslash continues it on the next line); the
lines after it, up to the next command, are what it prints (stdout, then stderr). In the
expected output:

- a number matches the number printed at the same place to the digits the doc shows:
  `0.7765` matches `0.776491` (both round to 0.7765), `1107` matches `1107.21`;
- `...` inside a line matches any text (wall times, round-off residuals such as 4e-13);
  a line that is only `...` matches any number of lines, none included;
- blank lines are ignored, runs of spaces count as one;
- a last line `[exit N]` says the command exits with status N (otherwise 0 is expected).

A block opened with `console slow` holds a command too slow for every test run (a tuning
search); it runs when the environment has GFLOW_DOC_SLOW=1.

The commands run in-process through `gflow.cli.main`, in a working directory where
`diagrams/` is the repository's, so files a command writes (`--out pid.csv`) are there for
the next command of the same document.
"""

from __future__ import annotations

import contextlib
import io
import re
import shlex
from dataclasses import dataclass

FENCE = re.compile(r"^```console( slow)?[ \t]*\n(.*?)^```", re.S | re.M)
NUMBER = r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?"
TOKEN = re.compile(rf"(\.\.\.)|({NUMBER})")
EXIT = re.compile(r"^\[exit (\d+)\]$")


@dataclass
class Command:
    """One `$ gflow ...` line of a doc: where it is, its argv and what it should print."""
    doc: str
    line: int
    text: str
    expected: list[str]
    status: int = 0
    slow: bool = False

    @property
    def where(self) -> str:
        return f"{self.doc}:{self.line}"


def parse_sessions(text: str, doc: str) -> list[Command]:
    """Every command of every console block of `text`, in order."""
    commands: list[Command] = []
    for block in FENCE.finditer(text):
        first = text.count("\n", 0, block.start(2)) + 1
        lines = block.group(2).splitlines()
        i = 0
        while i < len(lines):
            line = lines[i]
            if not line.startswith("$ "):
                if line.strip():
                    raise ValueError(f"{doc}:{first + i}: output before any '$ gflow' command")
                i += 1
                continue
            start, cmd = first + i, line[2:]
            while cmd.endswith("\\"):
                i += 1
                cmd = cmd[:-1] + " " + lines[i].strip()
            i += 1
            out: list[str] = []
            while i < len(lines) and not lines[i].startswith("$ "):
                out.append(lines[i])
                i += 1
            c = Command(doc, start, " ".join(cmd.split()), [ln for ln in out if ln.strip()],
                        slow=bool(block.group(1)))
            if c.expected and EXIT.match(c.expected[-1].strip()):
                c.status = int(EXIT.match(c.expected.pop().strip()).group(1))
            commands.append(c)
    return commands


def run_command(command: Command) -> tuple[int, list[str]]:
    """Run one command in-process; returns its exit status and its stdout + stderr lines."""
    from gflow.cli import main
    argv = shlex.split(command.text)
    if not argv or argv[0] != "gflow":
        raise ValueError(f"{command.where}: only gflow commands run in a console block: {command.text}")
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(argv[1:])
    lines = [ln.rpartition("\r")[2] for ln in (out.getvalue() + err.getvalue()).splitlines()]
    return status, [ln for ln in lines if ln.strip()]  # after a carriage return: what a terminal shows


def _decimals_step(number: str) -> float:
    """Half a unit in the last digit the doc shows, e.g. 0.00005 for '0.7765', 0.5 for '1107'."""
    mantissa, _, exponent = number.lower().partition("e")
    digits = len(mantissa.partition(".")[2])
    return 0.5 * 10.0 ** (int(exponent or 0) - digits)


def agrees(shown: str, value: float) -> bool:
    """Whether `value` rounds to the number `shown` to the digits it shows ('0.131', '1.0202')."""
    want = float(shown)
    return abs(value - want) <= _decimals_step(shown) * (1 + 1e-9) + 1e-12 * abs(want)


def figures(text: str, pattern: str) -> tuple[str, ...]:
    """The numbers a regular expression's groups find in a doc's text (whitespace-tolerant).

    A test reads the figures it checks out of the doc with this, so the doc and the test
    cannot disagree: `figures(paper, "stable below NUM ms")`, NUM standing for a number.
    """
    flat = " ".join(text.split())
    m = re.search(pattern.replace("NUM", f"({NUMBER})"), flat)
    if not m:
        raise AssertionError(f"the doc no longer says: {pattern}")
    return m.groups()


def line_matches(expected: str, actual: str) -> bool:
    """Whether one printed line matches one expected line (numbers to the digits shown)."""
    expected, actual = " ".join(expected.split()), " ".join(actual.split())
    pattern, numbers, pos = [], [], 0
    for m in TOKEN.finditer(expected):
        pattern.append(re.escape(expected[pos:m.start()]))
        if m.group(1):
            pattern.append(".*?")
        else:
            pattern.append(f"({NUMBER})")
            numbers.append(m.group(2))
        pos = m.end()
    pattern.append(re.escape(expected[pos:]))
    m = re.fullmatch("".join(pattern), actual)
    if not m:
        return False
    return all(agrees(want, float(got)) for want, got in zip(numbers, m.groups()))


def output_matches(expected: list[str], actual: list[str]) -> bool:
    """Whether the printed lines match the expected ones, `...` lines matching any run of lines."""
    memo: dict[tuple[int, int], bool] = {}

    def match(i: int, j: int) -> bool:
        if (i, j) not in memo:
            if i == len(expected):
                memo[i, j] = j == len(actual)
            elif expected[i].strip() == "...":
                memo[i, j] = match(i + 1, j) or (j < len(actual) and match(i, j + 1))
            else:
                memo[i, j] = j < len(actual) and line_matches(expected[i], actual[j]) and match(i + 1, j + 1)
        return memo[i, j]
    return match(0, 0)
