"""Diagnostics (file:line:col, what / why / fix) and gflow's exception tree.

Codes are stable: E1xx loading and parameters, E2xx graph, E3xx numerics, E4xx hardware.
Among E1xx, E14x are the limits on what is read (E140 encoding, E142 nesting, E143 values with
aliases expanded) and E15x the limits on a run (E150 steps, E151 logged values, E152 states);
docs/format.md lists them all.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from typing import Iterable, Sequence


@dataclass(frozen=True, order=True)
class Pos:
    """A 1-based position in a source file (PyYAML's marks are 0-based)."""

    file: str = "<diagram>"
    line: int = 0
    col: int = 0

    def __str__(self) -> str:
        if self.line <= 0:
            return self.file
        return f"{self.file}:{self.line}:{self.col}"


NOWHERE = Pos()


@dataclass(frozen=True)
class Diagnostic:
    """One problem found in a diagram: where, a stable code, what, why and how to fix it."""

    pos: Pos
    code: str
    what: str
    why: str = ""
    fix: str = ""
    severity: str = "error"  # error | warning

    def sort_key(self):
        return (self.pos.file, self.pos.line, self.pos.col, self.code, self.what)

    def format(self) -> str:
        lines = [f"{self.pos}: {self.severity}[{self.code}]: {self.what}"]
        if self.why:
            lines.append(f"  why: {self.why}")
        if self.fix:
            lines.append(f"  fix: {self.fix}")
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.format()


def edit_distance(a: str, b: str) -> int:
    """Optimal string alignment distance: insertions, deletions, substitutions and swaps of two
    neighbouring characters each count 1 (rk54 is one swap from rk45)."""
    prev2, prev = None, list(range(len(b) + 1))
    for i in range(1, len(a) + 1):
        cur = [i] + [0] * len(b)
        for j in range(1, len(b) + 1):
            cost = 0 if a[i - 1] == b[j - 1] else 1
            cur[j] = min(prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + cost)
            if prev2 is not None and i > 1 and j > 1 and a[i - 1] == b[j - 2] and a[i - 2] == b[j - 1]:
                cur[j] = min(cur[j], prev2[j - 2] + 1)
        prev2, prev = prev, cur
    return prev[len(b)]


def closest(word: str, choices: Iterable[str]) -> str | None:
    """The choice closest to word, or None when none is close: the fewest edits (a typo's swap,
    slip or missing letter), ties to the same length, then difflib's similarity for the rest."""
    word = str(word)
    names = [str(c) for c in choices]
    if not names:
        return None
    scored = [(edit_distance(word.lower(), c.lower()), abs(len(c) - len(word)),
               -difflib.SequenceMatcher(None, word, c).ratio(), k) for k, c in enumerate(names)]
    d, dl, _, k = min(scored)
    tied = sum(1 for e in scored if e[:2] == (d, dl))
    if d <= max(1, len(word) // 3) and tied == 1:  # u3 among u1, u2: no one choice is the typo
        return names[k]
    close = difflib.get_close_matches(word, names, n=1, cutoff=0.6)
    return close[0] if close else None


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """"did you mean 'x'?" for the closest of choices, or '' when none is close."""
    near = closest(word, choices)
    return f"did you mean '{near}'?" if near else ""


def ordered(diags: Iterable[Diagnostic]) -> list[Diagnostic]:
    """Sorted by position, each distinct diagnostic once (a subsystem file used twice is read twice)."""
    return sorted(dict.fromkeys(diags), key=Diagnostic.sort_key)


SHOWN_LIMIT = 100  # diagnostics printed before the rest are counted (`gflow check --all` prints every one)


def format_diagnostics(diags: Sequence[Diagnostic], limit: int | None = SHOWN_LIMIT) -> str:
    """The diagnostics in file order, at most `limit` of them written out (None: all), then the counts.

    A hostile or generated file can hold a million mistakes of one kind: the first `limit` say
    what and where, the rest are counted by code, and the summary counts them all."""
    ordered_ = ordered(diags)
    shown = ordered_ if limit is None else ordered_[:limit]
    text = "\n".join(d.format() for d in shown)
    rest = ordered_[len(shown):]
    if rest:
        codes: dict[str, int] = {}
        for d in rest:
            codes[d.code] = codes.get(d.code, 0) + 1
        text += (f"\n... {len(rest):,} more not shown ("
                 + ", ".join(f"{c} x {n:,}" for c, n in sorted(codes.items())) + "); `gflow check --all` shows every one")
    n_err = sum(1 for d in ordered_ if d.severity == "error")
    n_warn = len(ordered_) - n_err
    summary = f"{n_err:,} error{'s' if n_err != 1 else ''}"
    if n_warn:
        summary += f", {n_warn:,} warning{'s' if n_warn != 1 else ''}"
    return f"{text}\n{summary}"


class GflowError(Exception):
    """Root of every error gflow raises on purpose."""

    exit_status = 1


class DiagramError(GflowError, ValueError):
    """A diagram (or a command line that edits one) has mistakes; carries all of them."""

    exit_status = 2

    def __init__(self, diagnostics: Sequence[Diagnostic]):
        self.diagnostics = ordered(diagnostics)
        super().__init__(format_diagnostics(self.diagnostics))

    @property
    def errors(self) -> list[Diagnostic]:
        return [d for d in self.diagnostics if d.severity == "error"]


class UsageError(GflowError, ValueError):
    """A command-line mistake that is not about a diagram's contents."""

    exit_status = 2


class SimulationError(GflowError, RuntimeError):
    """A failure while running: says where (block) and when (t)."""

    def __init__(self, message: str, *, t: float | None = None, block: str | None = None,
                 code: str = "E300", cause: BaseException | None = None):
        self.t = t
        self.block = block
        self.code = code
        self.cause = cause
        where = []
        if block:
            where.append(f"block '{block}'")
        if t is not None:
            where.append(f"t = {t:.9g} s")
        prefix = f"error[{code}]: " + (" at ".join(where) + ": " if where else "")
        super().__init__(prefix + message)


class SolverError(SimulationError, ArithmeticError):
    """The solver could not continue: a NaN/Inf state, a step that cannot be taken."""


class BlockRuntimeError(SimulationError):
    """A block's function raised while running; carries block, t, u, x and the cause."""

    def __init__(self, message: str, *, t: float, block: str, u=None, x=None,
                 cause: BaseException | None = None):
        self.u = u
        self.x = x
        detail = message
        if u is not None:
            detail += f"; u = {u!r}"
        if x is not None:
            detail += f"; x = {_shown_values(x)}"
        super().__init__(detail, t=t, block=block, code="E301", cause=cause)


SHOWN_VALUES = 8  # a longer state (a delay's history) is shown by its ends


def _shown_values(x) -> str:
    if isinstance(x, (list, tuple)) and len(x) > SHOWN_VALUES:
        half = SHOWN_VALUES // 2
        return (f"[{', '.join(repr(v) for v in x[:half])}, ... ({len(x) - 2 * half} more), "
                f"{', '.join(repr(v) for v in x[-half:])}]")
    return repr(x)


class HardwareError(GflowError, OSError):
    """A device or transport failed: names the device or port and what was being done."""

    def __init__(self, message: str, *, device: str | None = None, code: str = "E400"):
        self.device = device
        self.code = code
        prefix = f"error[{code}]: " + (f"device '{device}': " if device else "")
        super().__init__(prefix + message)


class LinxProtocolError(HardwareError):
    """A LINX frame was malformed or did not answer the request (checksum, size, packet)."""

    def __init__(self, message: str, *, device: str | None = None, code: str = "E410"):
        super().__init__(message, device=device, code=code)


class LinxStatusError(HardwareError):
    """The board answered a request with a non-zero LINX status."""

    def __init__(self, message: str, status: int, *, device: str | None = None):
        self.status = status
        super().__init__(message, device=device, code="E420")


class DeviceTimeout(HardwareError, TimeoutError):
    """No (complete) answer within the timeout, after the allowed retries."""

    def __init__(self, message: str, *, device: str | None = None):
        super().__init__(message, device=device, code="E430")


@dataclass
class DiagnosticSink:
    """Collects diagnostics so a pass reports every mistake before failing."""

    items: list[Diagnostic] = field(default_factory=list)

    def error(self, pos: Pos, code: str, what: str, why: str = "", fix: str = "") -> None:
        self.items.append(Diagnostic(pos, code, what, why, fix, "error"))

    def warning(self, pos: Pos, code: str, what: str, why: str = "", fix: str = "") -> None:
        self.items.append(Diagnostic(pos, code, what, why, fix, "warning"))

    def extend(self, diags: Iterable[Diagnostic]) -> None:
        self.items.extend(diags)

    @property
    def has_errors(self) -> bool:
        return any(d.severity == "error" for d in self.items)

    def raise_if_errors(self) -> None:
        if self.has_errors:
            raise DiagramError(self.items)
