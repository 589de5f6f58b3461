"""One sweep end to end: variants from the specs, chunks to a runner, rows to the CSV, traces of the best."""

from __future__ import annotations

import csv
import os
import time
from typing import Iterable

import numpy as np

from ..budget import refuse_work
from ..errors import UsageError
from ..outputs import check_output
from .metrics import metric_spec
from .progress import Progress
from .result import SweepResult
from .runners import DEFAULT_BATCH_SIZE, Job, run_chunk, run_dask, run_processes, split_chunks
from .spec import as_specs, generate_variants, parse_grid, parse_random
from .table import SEED_COLUMN, STATUS_OK, cell_text, prepare_out, read_sweep, resolve_column, sweep_header
from .traces import write_traces


def _checked_outputs(out, batch_size, workers, keep_traces, trace_variants, traces, best) -> str | None:
    """Refuse inconsistent output and runner options before anything runs; return the traces file."""
    if out is not None and not out.lower().endswith(".csv"):
        raise UsageError(f"error: --out '{out}': a sweep is written as CSV\n  fix: end the name in .csv")
    if out is not None:
        check_output(out, (".csv",), "--out", command="sweep")
    if batch_size < 1:
        raise UsageError(f"error: --batch-size must be >= 1, got {batch_size}")
    if workers is not None and workers < 1:
        raise UsageError(f"error: --workers must be >= 1, got {workers}")
    if (keep_traces or trace_variants) and not (traces or out):
        raise UsageError("error: --keep-traces needs a file\n  fix: give --traces FILE.npz (or --out, which names it)")
    if keep_traces and not best:
        raise UsageError("error: --keep-traces K keeps the best K variants: say by what with --best METRIC\n"
                         "  fix: e.g. --best overshoot, or list variants with --trace-variants 3,17")
    traces = traces or (os.path.splitext(out)[0] + ".npz" if (keep_traces or trace_variants) else None)
    if traces is not None and not traces.lower().endswith(".npz"):
        raise UsageError(f"error: --traces '{traces}': traces are written as .npz\n  fix: end the name in .npz")
    if traces is not None:
        check_output(traces, (".npz",), "--traces", command="sweep")
    return traces


def _sweep_seed(random_specs, seed: int | None, resume: bool, out: str | None) -> int | None:
    """The random draws' seed: the one given, a resumed run's own, or a fresh one; None without draws."""
    if not random_specs:
        return None
    if seed is None and resume and out and os.path.exists(out):
        _, rows = read_sweep(out)  # the first run's seed, from its rows
        if rows and SEED_COLUMN in rows[0]:
            seed = int(rows[0][SEED_COLUMN])
    if seed is None:
        seed = int(np.random.SeedSequence().entropy % (2 ** 32))
    return seed


def _open_rows_file(out: str, columns: list[str], resume: bool):
    """The CSV to append rows to, with its header written when the file is new."""
    new = not (resume and os.path.exists(out))  # else the header is there, checked by prepare_out
    f = open(out, "w" if new else "a", newline="")
    writer = csv.writer(f)
    if new:
        writer.writerow(columns)
        f.flush()
    return f, writer


def _row_collector(rows: dict, reports: list, bar, columns: list[str], writer_file, writer):
    """The callback a runner hands each finished chunk: keep its rows and reports, count, write."""
    def finished(chunk_rows, chunk_reports):
        reports.extend(chunk_reports)
        for r in chunk_rows:
            if r["variant"] in rows:
                continue  # emitted as it finished
            rows[r["variant"]] = r
            if r["status"] != STATUS_OK:
                bar.failed += 1
            if writer_file is not None:
                writer.writerow([cell_text(r[c]) for c in columns])
        if writer_file is not None:
            writer_file.flush()  # rows survive a Ctrl-C or a crash
        bar.update(done=len(rows), partial=0.0)
    return finished


def _run_pending(job, pending, keys, finished, bar, rows, *, batch_size, workers, dask, cluster) -> None:
    """Hand the pending variants, in chunks, to the runner the options choose; finished gets each chunk."""
    parallel = cluster is not None or dask or (workers is not None and workers > 1)
    if not parallel:
        for chunk in split_chunks(pending, keys, batch_size, 1):
            n = len(chunk)
            start = len(rows)
            finished(*run_chunk(job, chunk, progress=lambda f, n=n, s=start: bar.update(
                                    done=len(rows), partial=max(0.0, s + f * n - len(rows))),
                                emit=lambda r: finished([r], [])))
    elif cluster is not None or dask:
        run_dask(job, split_chunks(pending, keys, batch_size, workers or 2), finished, cluster, workers)
    else:
        run_processes(job, split_chunks(pending, keys, batch_size, workers), finished, workers)


def _write_chosen_traces(result: SweepResult, job, variants, traces: str, best, keep_traces: int,
                         trace_variants) -> None:
    """Re-run the best keep_traces variants and those listed, and save their full traces."""
    chosen = [r["variant"] for r in result.best(best, keep_traces)] if keep_traces else []
    for i in trace_variants:
        if not 0 <= int(i) < len(variants):
            raise UsageError(f"error: --trace-variants {i}: the sweep has variants 0..{len(variants) - 1}")
        if int(i) not in chosen:
            chosen.append(int(i))
    write_traces(traces, job, [(i, variants[i]) for i in chosen])
    result.traces = traces


def sweep(path: str, *, grid=None, random=None, samples: int | None = None, seed: int | None = None,
          metrics: Iterable[str] = (), reference: str | float | None = None, band: float = 0.02,
          settings: dict | None = None, set: dict | None = None, out: str | None = None,
          resume: bool = False, overwrite: bool = False, workers: int | None = None, dask: bool = False,
          cluster: str | None = None, batch: bool = True, batch_size: int = DEFAULT_BATCH_SIZE,
          keep_traces: int = 0, trace_variants: Iterable[int] = (), traces: str | None = None,
          best: str | None = None, progress: bool = False, force: bool = False) -> SweepResult:
    """Run every variant of a diagram and return (and write to out, a CSV) one row per variant.

    grid: {key: 'start:stop:count' | 'a,b,c' | [values]} or ['key=spec', ...]; random: {key:
    'normal(mu,sigma)' | 'uniform(a,b)' | 'lognormal(median,s)'} or ['key=spec', ...], with
    samples draws from seed. metrics: signals whose step metrics become columns (against
    reference: a logged signal or a number). workers: local processes; dask / cluster: a Dask
    LocalCluster / the scheduler at that address. keep_traces: the best n by `best`, plus
    trace_variants, re-run and saved with their full traces to traces (.npz). A Ctrl-C ends
    the sweep with the rows finished so far (result.interrupted). A variant's run past the
    limits of gflow.budget is refused before any runs (DiagramError), unless force.
    """
    from .. import api
    from ..batch import group_keys, resolve_targets

    t0 = time.perf_counter()
    grid_specs = as_specs(grid, parse_grid)
    random_specs = as_specs(random, parse_random)
    traces = _checked_outputs(out, batch_size, workers, keep_traces, trace_variants, traces, best)

    diagram, checked, plan = api.check(path, settings=settings or {}, set=dict(set or {}))
    refuse_work(plan, checked.settings, force=force)
    targets = resolve_targets(checked, [s.key for s in grid_specs] + [s.key for s in random_specs])
    params = [t.key for t in targets]
    mspec = metric_spec(checked, metrics, reference, band)
    if best is not None:  # before running: a long sweep should not end in "no metric"
        best = resolve_column(best, mspec.columns(), "metric (--best)")

    seed = _sweep_seed(random_specs, seed, resume, out)
    variants = generate_variants(grid_specs, random_specs, samples, seed)
    job = Job(checked, targets, checked.settings, mspec, params, seed, batch, force)
    columns = sweep_header(params, mspec.columns(), seed is not None)
    done = prepare_out(out, columns, resume, overwrite, variants, params) if out else {}
    pending = [(i, v) for i, v in enumerate(variants) if i not in done]
    rows: dict[int, dict] = dict(done)
    reports: list = []

    bar = Progress(len(variants), len(done), enabled=progress)
    bar.failed = sum(1 for r in done.values() if r["status"] != STATUS_OK)
    writer_file = None
    interrupted = False
    try:
        writer_file, writer = _open_rows_file(out, columns, resume) if out else (None, None)
        finished = _row_collector(rows, reports, bar, columns, writer_file, writer)
        if pending:
            keys = group_keys(checked, targets, pending, checked.settings)
            _run_pending(job, pending, keys, finished, bar, rows, batch_size=batch_size, workers=workers,
                         dask=dask, cluster=cluster)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if writer_file is not None:
            writer_file.close()
        bar.close()

    ordered = [rows[i] for i in sorted(rows)]
    result = SweepResult(columns, ordered, params, mspec.columns(), len(variants), seed,
                         time.perf_counter() - t0, interrupted, out, None, len(done), reports)
    if not interrupted and (keep_traces or trace_variants):
        _write_chosen_traces(result, job, variants, traces, best, keep_traces, trace_variants)
    return result
