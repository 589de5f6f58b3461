"""The real-time run's streamed log: a CSV written and flushed one row a tick as the run goes."""

from __future__ import annotations

import csv
import os

import numpy as np

from gflow.errors import GflowError


class LogWriteError(GflowError, OSError):
    """The streamed log could not be written (a full disk, a folder gone) while the run went on."""


class StreamedLog:
    """The run's CSV, one row a tick, written and flushed as the run goes.

    The file is created with the first row, so a run that logs nothing (a failed open, a
    Ctrl-C before the first tick) leaves no empty file behind and an earlier file of that
    name as it was; that it can be written is checked at once, without touching it."""

    def __init__(self, path: str, names: list[str], units: dict | None = None):
        self.path = path
        self.names = names
        self.units = dict(units or {})
        self.rows = 0
        self._f = None
        self._w = None
        existed = os.path.exists(path)
        with open(path, "a", newline=""):    # OSError now, not at the first tick
            pass
        if not existed:
            os.remove(path)

    def _header(self, row) -> None:
        from gflow.results import _with_unit  # the same 'name [unit]' headers as Result.write_csv
        heads = []
        for name, v in zip(self.names, row):
            n = int(np.size(v))
            heads += [name] if np.ndim(v) == 0 else [f"{name}[{j}]" for j in range(n)]
        units = {**self.units, "t_actual": "s", "lateness": "s"}
        self._w.writerow(["t"] + [_with_unit(h, units) for h in heads + ["t_actual", "lateness"]])

    def _failed(self, e: OSError) -> LogWriteError:
        return LogWriteError(f"cannot write the log '{self.path}': {e.strerror or e} (it holds the first "
                             f"{self.rows} rows)")

    def write(self, t: float, row, t_actual: float) -> None:
        values = [t]
        for v in row:
            values.extend(np.ravel(np.asarray(v, dtype=float)).tolist())
        values += [t_actual, t_actual - t]
        try:
            if self._f is None:
                self._f = open(self.path, "w", newline="")
                self._w = csv.writer(self._f)
                self._header(row)
            self._w.writerow([repr(float(v)) for v in values])
        except OSError as e:
            raise self._failed(e) from None
        self.rows += 1

    def flush(self) -> None:
        if self._f is not None:
            try:
                self._f.flush()
            except OSError as e:
                raise self._failed(e) from None

    def close(self) -> LogWriteError | None:
        """Close the file; the error if its last rows could not be written."""
        if self._f is not None and not self._f.closed:
            try:
                self._f.close()
            except OSError as e:
                return self._failed(e)
        return None
