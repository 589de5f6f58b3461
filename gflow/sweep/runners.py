"""Where a sweep's chunks of variants run: in this process, in local worker processes, or on a Dask cluster."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

from ..errors import UsageError
from .metrics import MetricSpec
from .table import SEED_COLUMN, STATUS_FAILED, STATUS_OK, one_line

DEFAULT_BATCH_SIZE = 1000         # variants per batch: the per-step Python cost is shared by all of them
CLUSTER_TIMEOUT_S = 10            # how long to try to reach a Dask scheduler given with --cluster


@dataclass
class Job:
    """Everything a worker needs, as plain data: the checked diagram (no file is read there)."""

    checked: Any
    targets: list
    settings: Any
    metrics: MetricSpec
    params: list[str]
    seed: int | None
    batch: bool = True
    force: bool = False      # runs past the step limit go on (--force)

    def row(self, outcome, values: dict) -> dict:
        row: dict[str, Any] = {"variant": outcome.index}
        if self.seed is not None:
            row[SEED_COLUMN] = self.seed
        row.update({k: values[k] for k in self.params})
        failed = bool(outcome.error) or outcome.result is None
        row["status"] = STATUS_FAILED if failed else STATUS_OK
        cols = self.metrics.columns()
        vals = {} if failed else self.metrics.measure(outcome.result)
        row.update({c: vals.get(c, math.nan) for c in cols})
        row["error"] = one_line(outcome.error)
        return row


def run_chunk(job: Job, chunk: list[tuple[int, dict]], progress: Callable[[float], None] | None = None,
              emit: Callable[[dict], None] | None = None):
    """Rows of one chunk of variants (index, values), and how its groups ran; for workers too.

    emit(row), if given, hears each row as soon as its variant is done.
    """
    from ..batch import run_variants
    from ..library import load_library
    load_library()
    values = dict(chunk)
    on_outcome = None if emit is None else (lambda o: emit(job.row(o, values[o.index])))
    outcomes, reports = run_variants(job.checked, job.targets, chunk, job.settings, batch=job.batch,
                                     progress=progress, emit=on_outcome, force=job.force)
    return [job.row(o, v) for o, (_, v) in zip(outcomes, chunk)], reports


def split_chunks(pending: list[tuple[int, dict]], keys: dict, size: int, parts: int) -> list[list]:
    """Variants of one structure together, in chunks of at most size (split so that parts workers share them)."""
    groups: dict[Any, list] = {}
    for item in pending:
        groups.setdefault(keys.get(item[0]), []).append(item)
    out = []
    for g in groups.values():
        n = min(size, max(1, math.ceil(len(g) / parts)))
        out += [g[i:i + n] for i in range(0, len(g), n)]
    out.sort(key=lambda c: c[0][0])
    return out


def run_processes(job: Job, chunks: list, finished, workers: int) -> None:
    from concurrent.futures import ProcessPoolExecutor, as_completed
    pool = ProcessPoolExecutor(max_workers=workers)
    try:
        futures = [pool.submit(run_chunk, job, c) for c in chunks]
        for f in as_completed(futures):
            finished(*f.result())
    except KeyboardInterrupt:
        pool.shutdown(wait=False, cancel_futures=True)  # the workers had the Ctrl-C too
        raise
    pool.shutdown()


def run_dask(job: Job, chunks: list, finished, address: str | None, workers: int | None) -> None:
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise UsageError("error: --dask / --cluster need Dask distributed, which is not installed\n"
                         "  fix: pip install 'gflow[dask]'") from None
    cluster = None
    if address is None:
        # ':0': any free port for the scheduler's web server (it runs even without the dashboard)
        cluster = LocalCluster(n_workers=workers or 2, threads_per_worker=1, processes=True,
                               dashboard_address=":0")
        client = Client(cluster)
    else:
        try:
            client = Client(address, timeout=f"{CLUSTER_TIMEOUT_S}s")
        except (OSError, TimeoutError) as e:
            raise UsageError(f"error: --cluster {address}: cannot reach the Dask scheduler: {e}\n"
                             "  fix: start one (dask scheduler; dask worker ADDRESS) or check the address") from None
    try:
        shared = client.scatter(job, broadcast=True)
        futures = [client.submit(run_chunk, shared, c, pure=False) for c in chunks]
        for f in as_completed(futures):
            finished(*f.result())
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
