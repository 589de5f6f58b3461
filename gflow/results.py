"""Traces of a run: time and logged signals as numpy arrays, with CSV and NPZ out."""

from __future__ import annotations

import csv
import os
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class Result:
    """What a run logged: `result.t`, `result["beam.y"]`, the run statistics and settings."""

    t: np.ndarray
    data: dict[str, np.ndarray]
    stats: Any = None
    settings: Any = None
    interrupted: bool = False
    error: Exception | None = None
    name: str = ""
    extra: dict = field(default_factory=dict)  # e.g. real-time columns (t_actual, lateness)
    units: dict = field(default_factory=dict)  # signal -> unit label (CSV headers 'name [unit]', plots)

    @classmethod
    def from_rows(cls, names, times, rows, **kw) -> "Result":
        """One array per logged signal from the rows the loop recorded (one tuple per time)."""
        n = min(len(times), len(rows))  # a Ctrl-C may land between the two appends
        t = np.asarray(times[:n], dtype=float)
        data = {}
        for k, name in enumerate(names):
            col = [r[k] for r in rows[:n]]
            if any(np.ndim(v) for v in col):  # vector signals (or a batch): one row per time
                data[name] = np.asarray(np.broadcast_arrays(*col), dtype=float)
            else:
                data[name] = np.asarray(col, dtype=float)
        return cls(t, data, **kw)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.data[name]
        except KeyError:
            import difflib
            close = difflib.get_close_matches(name, self.data, n=1)
            hint = f"; did you mean '{close[0]}'?" if close else f"; logged: {', '.join(self.data)}"
            raise KeyError(f"'{name}' was not logged{hint}") from None

    def __contains__(self, name: str) -> bool:
        return name in self.data

    @property
    def names(self) -> list[str]:
        return list(self.data)

    # --- in a notebook (gflow.notebook): the summary and the plot of the logged signals
    def __repr__(self) -> str:
        from .notebook import result_text
        return result_text(self)

    def _repr_html_(self) -> str:
        from .notebook import result_html
        return result_html(self)

    def _repr_png_(self) -> bytes | None:
        from .notebook import result_png
        return result_png(self)

    def to_pandas(self):
        """A pandas DataFrame indexed by time ('t', in s), one column per logged signal (a vector signal
        as name[0], name[1], ..., as in the CSV), the extra columns after them; the units in
        `df.attrs["units"]` (column -> unit). Needs pandas: the `notebook` extra."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("Result.to_pandas() needs pandas, which gflow does not install by itself: "
                              "pip install 'gflow[notebook]' (or pip install pandas)") from None
        heads, cols = self.columns()
        n = len(self.t)
        df = pd.DataFrame({h: np.asarray(c, dtype=float)[:n] for h, c in zip(heads[1:], cols[1:])},
                          index=pd.Index(np.asarray(self.t, dtype=float), name="t"))
        df.attrs["units"] = {h: u for h in heads[1:] if (u := _unit_of(h, self.units))}
        df.attrs["name"] = self.name
        return df

    @property
    def ok(self) -> bool:
        return self.error is None and not self.interrupted

    def raise_for_error(self) -> "Result":
        """Raise the run's error (a SimulationError) or KeyboardInterrupt if it did not finish; else self.

        A failed run still returns what it logged (`gflow.run` never loses data); call this
        when a script should stop on a failure: `r = model.run().raise_for_error()`.
        """
        if self.error is not None:
            raise self.error
        if self.interrupted:
            raise KeyboardInterrupt(f"run interrupted at t = {self.t[-1] if len(self.t) else 0:.6g} s")
        return self

    def columns(self) -> tuple[list[str], list[np.ndarray]]:
        """Flat columns: vector signals become name[0], name[1], ..."""
        heads, cols = ["t"], [self.t]
        for n, v in self.data.items():
            if v.ndim <= 1:
                heads.append(n)
                cols.append(v)
            else:
                flat = v.reshape(len(v), -1)
                for j in range(flat.shape[1]):
                    heads.append(f"{n}[{j}]")
                    cols.append(flat[:, j])
        for n, v in self.extra.items():
            heads.append(n)
            cols.append(np.asarray(v, dtype=float))
        return heads, cols

    def write(self, path: str) -> str:
        """Write the log to path: .csv (a header row, then one row per time) or .npz."""
        ext = output_format(path)
        if ext == ".npz":
            self.write_npz(path)
        else:
            self.write_csv(path)
        return path

    def write_csv(self, path: str) -> None:
        heads, cols = self.columns()
        heads = ["t"] + [_with_unit(h, self.units) for h in heads[1:]]
        n = len(self.t)
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(heads)
            table = np.column_stack([np.asarray(c, dtype=float)[:n] for c in cols]) if n else np.zeros((0, len(cols)))
            for row in table.tolist():
                w.writerow([repr(v) for v in row])  # repr: the shortest text that reads back exactly

    def write_npz(self, path: str) -> None:
        arrays = {"t": self.t}
        arrays.update(self.data)
        arrays.update({k: np.asarray(v) for k, v in self.extra.items()})
        if self.units:
            arrays[UNITS_KEY] = np.array([f"{k}\t{u}" for k, u in self.units.items()])
        np.savez(path, **arrays)


UNITS_KEY = "__units__"
_UNIT_RE = re.compile(r"(.*\S) \[([^\[\]]*)\]")


def _unit_of(head: str, units: dict) -> str:
    """The unit of a flat column: a vector signal's name[k] has its signal's unit."""
    m = _COLUMN_RE.fullmatch(head)
    return units.get(m.group(1) if m else head) or units.get(head) or ""


def _with_unit(head: str, units: dict) -> str:
    unit = _unit_of(head, units)
    return f"{head} [{unit}]" if unit else head


def split_unit(head: str) -> tuple[str, str]:
    """'beam.y [mm]' -> ('beam.y', 'mm'); a header without a unit -> (head, '')."""
    m = _UNIT_RE.fullmatch(head.strip())
    return (m.group(1), m.group(2)) if m else (head.strip(), "")


OUTPUT_FORMATS = (".csv", ".npz")


def output_format(path: str) -> str:
    """The file's format from its extension; ValueError for one gflow does not write."""
    ext = os.path.splitext(path)[1].lower()
    if ext not in OUTPUT_FORMATS:
        raise ValueError(f"cannot write '{path}': the file name must end in .csv or .npz")
    return ext


_COLUMN_RE = re.compile(r"(.*)\[(\d+)\]")


def read_run(path: str) -> Result:
    """Read a run written by Result.write (CSV or NPZ); CSV columns name[0], name[1], ... become one array."""
    if path.lower().endswith(".npz"):
        with np.load(path) as z:
            data = {k: z[k] for k in z.files if k not in ("t", UNITS_KEY)}
            units = dict(str(e).split("\t", 1) for e in z[UNITS_KEY]) if UNITS_KEY in z.files else {}
            return Result(z["t"], data, name=os.path.splitext(os.path.basename(path))[0], units=units)
    with open(path, newline="") as f:
        r = csv.reader(f)
        try:
            heads = next(r)
        except StopIteration:
            raise ValueError(f"{path}: empty file, expected a header row 't,...'") from None
        rows = [list(map(float, row)) for row in r if row]
    split = [split_unit(h) for h in heads]
    heads = [h for h, _ in split]
    units = {}
    for h, u in split[1:]:
        if u:
            m = _COLUMN_RE.fullmatch(h)
            units[m.group(1) if m else h] = u
    if not heads or heads[0] != "t":
        raise ValueError(f"{path}: first column must be 't', found '{heads[0] if heads else ''}'")
    arr = np.array(rows, dtype=float).reshape(-1, len(heads))
    data: dict[str, np.ndarray] = {}
    groups: dict[str, list[tuple[int, int]]] = {}
    for k, h in enumerate(heads[1:], start=1):
        m = _COLUMN_RE.fullmatch(h)
        if m:
            groups.setdefault(m.group(1), []).append((int(m.group(2)), k))
            data.setdefault(m.group(1), None)  # keep the column order
        else:
            data[h] = arr[:, k]
    for name, cols in groups.items():
        idx = [k for _, k in sorted(cols)]
        data[name] = arr[:, idx]
    return Result(arr[:, 0], data, name=os.path.splitext(os.path.basename(path))[0], units=units)
