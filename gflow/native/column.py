"""A column of a Simulation's log (its times, or its rows) that the C loop fills a block at a time.

The Python loop appends one entry at a time (a float, a tuple of floats); the C loop adds the
rows of a segment as one array, kept as it is: no list of Python floats is made of it, and the
Result takes the whole column as one array (`array()`). Read by index (the real-time runner's
`sim.times[n]`, `sim.rows[n]`) it gives what the Python loop would have appended.
"""

from __future__ import annotations

from bisect import bisect_right

import numpy as np


class Column:
    """Entries in order: the Python loop's (lists of them) and the C loop's blocks (arrays, one entry per row)."""

    __slots__ = ("parts", "starts", "n")

    def __init__(self, items=()):
        self.parts: list = [list(items)]
        self.starts = [0]
        self.n = len(self.parts[0])

    def append(self, v) -> None:
        last = self.parts[-1]
        if not isinstance(last, list):
            last = []
            self.parts.append(last)
            self.starts.append(self.n)
        last.append(v)
        self.n += 1

    def add(self, block: np.ndarray) -> None:
        """The C's entries: a (k,) array of times or a (k, m) array of rows (kept: pass a copy)."""
        if len(block):
            self.parts.append(block)
            self.starts.append(self.n)
            self.n += len(block)

    def __len__(self) -> int:
        return self.n

    def _entry(self, part, i: int):
        if isinstance(part, list):
            return part[i]
        v = part[i]
        return float(v) if part.ndim == 1 else tuple(v.tolist())

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(self.n))]
        if i < 0:
            i += self.n
        if not 0 <= i < self.n:
            raise IndexError("log index out of range")
        p = bisect_right(self.starts, i) - 1
        return self._entry(self.parts[p], i - self.starts[p])

    def __iter__(self):
        for part in self.parts:
            if isinstance(part, list):
                yield from part
            else:
                for k in range(len(part)):
                    yield self._entry(part, k)

    def array(self, n: int, width: int | None = None) -> np.ndarray:
        """The first n entries as one float array: (n,) of times, or (n, width) of rows."""
        pieces = []
        for part in self.parts:
            if not len(part):
                continue
            a = np.asarray(part, dtype=float)
            pieces.append(a if width is None else a.reshape(len(part), width))
        if not pieces:
            return np.zeros((0,) if width is None else (0, width))
        return np.concatenate(pieces)[:n]
