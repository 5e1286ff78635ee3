"""The ``sioc fleet`` job: recordings on Dask, a resumable table, the pooled estimate.

:func:`run_fleet` finds the recordings, skips those an earlier run with the same results
file already did (same path, size and mtime), runs the others with
:func:`sioc_ros.fleet.task.run_recording` on a Dask cluster — an embedded
``LocalCluster`` (one single-threaded worker *process* per core: the estimator is
CPU-bound Python, so threads would share one GIL), bound to 127.0.0.1, or the scheduler
at ``scheduler`` — journals each finished row, pools the estimates
(:func:`sioc_ros.pipeline.pool.pool`) and writes the table.
"""

from __future__ import annotations

import contextlib
import importlib.util
import logging
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np

from sioc_core.errors import SiocError
from sioc_ros.fleet.inputs import Recording, find_recordings
from sioc_ros.fleet.table import Journal, read_previous, write_table
from sioc_ros.fleet.task import error_row, run_recording
from sioc_ros.pipeline.params import load_problem
from sioc_ros.pipeline.pool import DEFAULT_LEVEL, Pooled, pool

if TYPE_CHECKING:
    from collections.abc import Iterator

    from sioc_core.problem import Problem

__all__ = ['FleetError', 'FleetOptions', 'FleetResult', 'run_fleet']

#: Dashboard of the embedded cluster unless told otherwise (loopback only).
DASHBOARD = '127.0.0.1:8787'


class FleetError(SiocError):
    """The job cannot start: no recording, a bad option, no Dask, no scheduler."""


@dataclass
class FleetOptions:
    """What ``sioc fleet`` was asked (the command-line options, typed).

    ``workers`` (embedded cluster; default one per core), ``scheduler`` (address of an
    existing cluster instead), ``dashboard`` (``host:port`` of the embedded cluster's
    dashboard, ``None``: off), ``timeout`` (seconds per recording, ``None``: none),
    ``level`` (of the pooled tests), ``retry_errors`` (rerun the error rows of an
    earlier run too), ``plot`` (figure file), ``progress`` (``None``: on a terminal),
    ``allow_code`` (``--allow-code``: a ``system.model`` factory may run).
    """

    config: str
    inputs: list[str]
    out: str
    fmt: str = 'parquet'
    method: str | None = None
    bag_options: dict[str, Any] = field(default_factory=dict)
    workers: int | None = None
    scheduler: str | None = None
    dashboard: str | None = DASHBOARD
    timeout: float | None = 600.0
    level: float = DEFAULT_LEVEL
    retry_errors: bool = False
    plot: str | None = None
    progress: bool | None = None
    allow_code: bool = False


@dataclass
class FleetResult:
    """What a job did: every row (in path order), the pool, and the counts."""

    rows: list[dict[str, Any]]
    pooled: Pooled | None
    pool_error: str | None
    ran: int
    reused: int
    problem: Problem
    #: Seconds from the first task submitted to the last row received (no cluster start).
    run_seconds: float = 0.0

    @property
    def failed(self) -> int:
        """Rows with an error."""
        return sum(1 for r in self.rows if r.get('error'))


def default_workers() -> int:
    """One worker per core this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


@contextlib.contextmanager
def _deferred_signals() -> Iterator[None]:
    """Hold SIGINT / SIGTERM while the cluster starts, then deliver them.

    A LocalCluster interrupted half-started leaves workers Dask cannot close (a traceback
    at exit); held, the signal arrives once it is up and closes it cleanly.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[int] = []
    previous = {sig: signal.signal(sig, lambda signum, _frame: held.append(signum))
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if held:
            signal.raise_signal(held[0])


@contextlib.contextmanager
def dask_client(opts: FleetOptions, stream: TextIO) -> Iterator[Any]:
    """A ``distributed.Client``: of ``opts.scheduler``, or of an embedded LocalCluster."""
    try:
        from distributed import Client, LocalCluster  # noqa: PLC0415
    except ImportError:
        msg = ("sioc fleet needs Dask: pip install -e '.[fleet]' (scripts/setup.sh "
               'installs it)')
        raise FleetError(msg) from None
    if opts.scheduler is not None:
        try:
            client = Client(opts.scheduler, timeout='20s')
        except (OSError, TimeoutError) as exc:
            msg = f'--scheduler {opts.scheduler}: cannot connect ({exc})'
            raise FleetError(msg) from None
        with client:
            count = len(client.scheduler_info().get('workers', {}))
            stream.write(f'fleet: scheduler {opts.scheduler}, {count} workers; dashboard '
                         f'{client.dashboard_link}\n')
            yield client
        return
    workers = opts.workers or default_workers()
    if workers < 1:
        msg = f'--workers must be 1 or more, got {workers}'
        raise FleetError(msg)
    dashboard, link = opts.dashboard, 'off'
    if dashboard is not None and importlib.util.find_spec('bokeh') is None:
        dashboard, link = None, 'off (needs bokeh: pip install bokeh)'
    with _deferred_signals():
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               host='127.0.0.1', dashboard_address=dashboard,
                               silence_logs=logging.ERROR)
    with cluster, Client(cluster) as client:
        if dashboard is not None:
            link = cluster.dashboard_link
        stream.write(f'fleet: local cluster of {workers} worker processes at '
                     f'{cluster.scheduler_address}; dashboard {link}\n')
        yield client


def _run_jobs(client: Any, todo: list[Recording], opts: FleetOptions, journal: Journal,
              stream: TextIO) -> list[dict[str, Any]]:
    from distributed import as_completed  # noqa: PLC0415

    from sioc_ros.pipeline.bag import Progress  # noqa: PLC0415

    config = os.path.abspath(opts.config)
    futures = client.map(run_recording, todo, config=config, method=opts.method,
                         bag_options=opts.bag_options or None, timeout=opts.timeout,
                         allow_code=opts.allow_code, pure=False)
    which = {f.key: rec for f, rec in zip(futures, todo, strict=True)}
    show = opts.progress if opts.progress is not None else stream.isatty()
    bar = Progress(len(todo), stream, 'fleet', 'recordings') if show and todo else None
    rows = []
    try:
        for future in as_completed(futures):
            rec = which[future.key]
            try:
                row = future.result()
            except Exception as exc:  # noqa: BLE001 - a worker died on it (KilledWorker...)
                row = error_row(rec, f'{rec.path}: the task failed: {type(exc).__name__}: '
                                     f'{exc}')
            journal.append(row)
            rows.append(row)
            if bar is not None:
                bar.update(len(rows), final=len(rows) == len(todo))
    finally:
        if bar is not None:
            bar.close()
    return rows


def _pool_rows(rows: list[dict[str, Any]], problem: Problem,
               level: float) -> tuple[Pooled | None, str | None]:
    """Pool the rows without an error, and set their pooling columns."""
    good = [r for r in rows if not r.get('error')]
    n_f = problem.model.n_f
    for row in rows:
        row.update(pooled=False, mahalanobis=None, p_value=None, differs=None,
                   pool_note='failed' if row.get('error') else None)
    weights = [None if r.get('weights') is None else np.asarray(r['weights']) for r in good]
    covs = [None if r.get('covariance') is None
            else np.asarray(r['covariance']).reshape(n_f, n_f) for r in good]
    try:
        pooled = pool(weights, covs, problem.normalization, level)
    except ValueError as exc:
        text = str(exc)
        if 'no covariance' in text:
            text += ('; the noisy estimator gives one: a noise section in the problem file '
                     '(docs/noise.md)')
        for row in good:
            row['pool_note'] = text
        return None, text
    for i, row in enumerate(good):
        tested = bool(np.isfinite(pooled.distance[i]))
        row.update(pooled=bool(pooled.used[i]), pool_note=pooled.notes[i] or None,
                   mahalanobis=float(pooled.distance[i]) if tested else None,
                   p_value=float(pooled.distance_p[i]) if tested else None,
                   differs=bool(pooled.differs[i]) if tested else None)
    return pooled, None


def _previous(opts: FleetOptions) -> dict[tuple[str, int, int], dict[str, Any]]:
    """The rows of an earlier run with this ``--out`` (its directory is made if needed)."""
    try:
        Path(opts.out).parent.mkdir(parents=True, exist_ok=True)
        return read_previous(opts.out, opts.fmt)
    except Exception as exc:  # noqa: BLE001 - pyarrow, csv, json, OS: all "cannot read it"
        msg = (f'--out {opts.out}: cannot read the earlier results ({type(exc).__name__}: '
               f'{exc}); is --format {opts.fmt} right? Else move the file away')
        raise FleetError(msg) from None


def run_fleet(opts: FleetOptions, stream: TextIO | None = None) -> FleetResult:
    """Run the job (see the module docstring); the summary is :func:`summary`'s.

    Raises
    ------
    FleetError
        No recording found, a bad option, Dask missing, an unreachable scheduler.
    SiocError
        A bad problem file (checked once, before anything runs).
    """
    stream = sys.stderr if stream is None else stream
    problem = load_problem(opts.config, allow_code=opts.allow_code)
    problem.estimator(opts.method)  # a bad method stops here, not once per recording
    if opts.fmt not in ('parquet', 'csv'):
        msg = f'--format {opts.fmt!r}: expected parquet or csv'
        raise FleetError(msg)
    recs, unmatched = find_recordings(opts.inputs)
    ours = {os.path.abspath(opts.out), str(Journal(os.path.abspath(opts.out)).path)}
    recs = [rec for rec in recs if rec.path not in ours]  # the results in an input dir
    for item in unmatched:
        stream.write(f'sioc: warning: {item}: no recording (no file matches)\n')
    if not recs:
        msg = 'no recording found in ' + ' '.join(opts.inputs)
        raise FleetError(msg)
    previous = _previous(opts)
    done: dict[tuple[str, int, int], dict[str, Any]] = {}
    todo = []
    for rec in recs:
        row = previous.get(rec.key)
        if row is not None and rec.kind != 'missing' and not (opts.retry_errors
                                                               and row.get('error')):
            done[rec.key] = row
        else:
            todo.append(rec)
    stream.write(f'fleet: {len(recs)} recordings, {len(done)} done by an earlier run, '
                 f'{len(todo)} to run\n')
    journal = Journal(opts.out)
    start = time.perf_counter()
    run_seconds = 0.0
    try:
        if todo:
            with dask_client(opts, stream) as client:
                begin = time.perf_counter()
                for row in _run_jobs(client, todo, opts, journal, stream):
                    done[(row['path'], row['size'], row['mtime_ns'])] = row
                run_seconds = time.perf_counter() - begin
    finally:
        journal.close()
    rows = [done[rec.key] for rec in recs]
    pooled, pool_error = _pool_rows(rows, problem, opts.level)
    write_table(opts.out, rows, opts.fmt)
    journal.remove()
    if opts.plot is not None and pooled is not None:
        from sioc_ros.fleet.figure import plot_fleet  # noqa: PLC0415

        plot_fleet(opts.plot, rows, pooled, problem.model.labels)
    result = FleetResult(rows, pooled, pool_error, len(todo), len(recs) - len(todo),
                         problem, run_seconds)
    stream.write(f'fleet: {len(todo)} run in {time.perf_counter() - start:.1f} s\n')
    return result


def _weights_text(labels: list[str], q: np.ndarray, std: np.ndarray) -> str:
    return '\n'.join(f'  {lab:>10} {v:12.6g} ± {2 * s:.3g}' for lab, v, s
                     in zip(labels, q, std, strict=True))


def summary(result: FleetResult, out: str) -> str:
    """The text printed at the end: counts, pooled estimate, test, recordings that differ."""
    rows, p = result.rows, result.pooled
    labels = list(result.problem.model.labels)
    lines = [f'fleet: {len(rows)} recordings: {len(rows) - result.failed} estimated, '
             f'{result.failed} failed (error column); {result.ran} run now, '
             f'{result.reused} from an earlier run; results: {out}']
    if p is None:
        lines.append(f'fleet: no pooled estimate: {result.pool_error}')
        return '\n'.join(lines) + '\n'
    tested = int(np.isfinite(p.distance).sum())
    left = tested - int(p.used.sum())
    lines.append(f'pooled estimate of {int(p.used.sum())} recordings'
                 + (f' ({left} that differ left out)' if left else '') + ' (± 2 std):')
    lines.append(_weights_text(labels, p.weights, p.std))
    verdict = 'not rejected' if p.homogeneous else 'REJECTED'
    lines.append(f'one cost for all: {verdict} at level {p.level:g} (chi2 = '
                 f'{p.statistic:.1f}, dof = {p.dof}, p = {p.p_value:.3g})')
    odd = [(float(p.distance[i]), rows_i) for i, rows_i in
           enumerate(r for r in rows if not r.get('error')) if p.differs[i]]
    lines.append(f'recordings that differ (Mahalanobis distance from the others above '
                 f'{p.threshold:.2f}, level {p.level:g} / {tested}): {len(odd)}')
    lines += [f'  {d:10.2f}  {row["path"]}' for d, row in sorted(odd, key=lambda t: -t[0])]
    return '\n'.join(lines) + '\n'
