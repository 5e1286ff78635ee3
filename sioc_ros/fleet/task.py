"""One recording through ``sioc estimate``'s pipeline, as one row of the results.

:func:`run_recording` is what each Dask task runs. It calls
:func:`sioc_ros.cli.main.estimate_records`, the function behind ``sioc estimate`` (CSV)
and bag estimation (:func:`sioc_ros.pipeline.bag.estimate_bag`), in the worker's own
process, and never raises: a recording that cannot be estimated (corrupt, not a
recording, not of this problem, over the time limit) is a row whose ``error`` says why.
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import os
import socket
import threading
import time
from datetime import datetime, timezone
from typing import TYPE_CHECKING, Any

from sioc_core.errors import SiocError

if TYPE_CHECKING:
    from collections.abc import Iterator

    from sioc_core.records import Estimate
    from sioc_ros.fleet.inputs import Recording

__all__ = ['RecordingTimeout', 'deadline', 'error_row', 'run_recording']

#: Longest warning text kept in a row.
MAX_TEXT = 2000


class RecordingTimeout(BaseException):
    """A recording took longer than the per-recording time limit.

    A ``BaseException``, as ``KeyboardInterrupt``: it is raised asynchronously at any
    bytecode, and the ``except Exception`` of the code it interrupts (a bag reader turning
    any storage failure into a ``BagError``) must not take it for that code's own error.
    """


@contextlib.contextmanager
def deadline(seconds: float | None) -> Iterator[None]:
    """Raise :class:`RecordingTimeout` in this thread once ``seconds`` have passed.

    A timer thread sets the exception asynchronously (``PyThreadState_SetAsyncExc``); it
    is raised at the next Python bytecode, so a single long native call (one scipy
    routine) finishes first. A pending exception not yet raised when the block ends is
    cleared. ``None``: no limit.
    """
    if seconds is None:
        yield
        return
    target = threading.get_ident()
    lock = threading.Lock()
    state = {'armed': True, 'fired': False}

    def fire() -> None:
        with lock:
            if state['armed']:
                state['fired'] = True
                ctypes.pythonapi.PyThreadState_SetAsyncExc(
                    ctypes.c_ulong(target), ctypes.py_object(RecordingTimeout))

    timer = threading.Timer(seconds, fire)
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        with lock:
            state['armed'] = False
            if state['fired']:  # raised already, or still pending: clear a pending one
                ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(target), None)
        timer.cancel()


def _clip(text: str) -> str:
    text = text.strip()
    return text if len(text) <= MAX_TEXT else text[:MAX_TEXT - 3] + '...'


def error_row(rec: Recording, error: str, wall: float = 0.0) -> dict[str, Any]:
    """The row of a recording that could not be estimated."""
    row = _base(rec)
    row.update(error=_clip(error), wall_s=wall)
    return row


def _base(rec: Recording) -> dict[str, Any]:
    return {'path': rec.path, 'size': rec.size, 'mtime_ns': rec.mtime_ns, 'kind': rec.kind,
            'method': None, 'error': None, 'weights': None, 'std': None,
            'covariance': None, 'final_step': None, 'certified': False, 'reason': None,
            'identifications': 0, 'pairs': 0, 'skipped': 0, 'bad_input': 0,
            'missing_steps': 0, 'warning': None, 'wall_s': 0.0,
            'worker': f'{socket.gethostname()}:{os.getpid()}',
            'finished': datetime.now(timezone.utc).isoformat(timespec='seconds')}


def _floats(values: Any) -> list[float] | None:
    return None if values is None else [float(v) for v in values.ravel()]


def _fill(row: dict[str, Any], records: list[Estimate], counts: dict[str, int]) -> None:
    """The final estimate (the last identification's record) and the counts."""
    last = next((r for r in reversed(records) if r.identified), None)
    row.update(pairs=len(records), identifications=sum(r.identified for r in records),
               skipped=sum(r.action == 'skip' for r in records),
               bad_input=int(counts.get('bad_input', 0)),
               missing_steps=int(counts.get('missing_steps', 0)))
    if last is None:
        row['reason'] = records[-1].reason if records else None
        return
    row.update(weights=_floats(last.weights), std=_floats(last.std),
               covariance=_floats(last.covariance), final_step=int(last.step),
               certified=bool(last.certified), reason=last.reason)


def run_recording(rec: Recording, config: str, method: str | None = None,
                  bag_options: dict[str, Any] | None = None,
                  timeout: float | None = None, *,
                  allow_code: bool = False) -> dict[str, Any]:
    """The row of one recording: ``sioc estimate CONFIG --data PATH``'s final estimate.

    Parameters
    ----------
    rec : Recording
        The recording (its path must exist where this runs).
    config : str
        The problem file (path as seen where this runs).
    method : str, optional
        ``estimator.method`` override (``sioc estimate --method``).
    bag_options : dict, optional
        ``state_topic`` / ``control_topic`` for bags (``--state-topic``, ...).
    timeout : float, optional
        Seconds after which the recording is an error row (:func:`deadline`).
    allow_code : bool, optional
        ``--allow-code``: a ``system.model`` factory of the problem file may run.

    Returns
    -------
    dict
        The columns of :data:`sioc_ros.fleet.table.COLUMNS` but the pooling ones; the
        final estimate is the last identification's ``weights``, ``std``,
        ``covariance`` (row-major), ``certified`` and ``reason``.
    """
    from sioc_ros.cli.main import estimate_records  # noqa: PLC0415 - on the worker

    start = time.perf_counter()
    row = _base(rec)
    counts: dict[str, int] = {}
    err = io.StringIO()
    try:
        if rec.kind == 'missing':
            msg = f'{rec.path}: no such file or directory'
            raise SiocError(msg)
        with contextlib.redirect_stderr(err), deadline(timeout):
            problem, records = estimate_records(config, rec.path, method, bag_options,
                                                counts=counts, allow_code=allow_code)
        row['method'] = method or problem.method
        _fill(row, records, counts)
    except RecordingTimeout:
        row['error'] = f'{rec.path}: timeout, not done after {timeout:g} s'
    except SiocError as exc:
        row['error'] = _clip(str(exc))
    except Exception as exc:  # noqa: BLE001 - any failure of one recording is its row
        row['error'] = _clip(f'{rec.path}: {type(exc).__name__}: {exc}')
    warning = err.getvalue()
    row['warning'] = _clip(warning) if warning.strip() else None
    row['wall_s'] = time.perf_counter() - start
    row['finished'] = datetime.now(timezone.utc).isoformat(timespec='seconds')
    return row
