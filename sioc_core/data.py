"""Trajectory CSV files: ``step,x1,…,xn,u1,…,um``, one row per time step.

A row whose values are not all finite, or hold a magnitude above :data:`MAX_MAGNITUDE`,
is a bad sample, as the live node sees a bad message: :func:`read_csv` skips it and
reports it (its step is then missing, so the estimator breaks the sequence there), or
refuses the file naming the line. So is a row whose step repeats the previous one or
goes back (``duplicate_step``, ``step_backwards``: a bag counts such messages as
``duplicate_stamp`` / ``stamp_backwards``). A row that is not numbers, a step outside
±2^62, or the wrong number of columns means the file is not a trajectory of this
problem: always refused. A UTF-8 byte-order mark before the header is accepted.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from sioc_core.errors import SiocError

if TYPE_CHECKING:
    from numpy.typing import NDArray

    Array = NDArray[np.float64]

__all__ = ['MAX_MAGNITUDE', 'MAX_STEP', 'DataError', 'SkippedRow', 'csv_header', 'read_csv',
           'value_fault', 'write_csv']

#: Values beyond this magnitude are refused as absurd (their squares would overflow);
#: the node's limit for messages (``sioc_ros.pipeline.convert.MAX_MAGNITUDE``).
MAX_MAGNITUDE = 1e150

#: Largest step label (in magnitude): steps are stored as int64 and differenced.
MAX_STEP = 2**62


class DataError(SiocError):
    """A trajectory file cannot be read, or does not match the problem."""


def csv_header(n: int, m: int) -> list[str]:
    """``['step', 'x1', …, 'xn', 'u1', …, 'um']``."""
    return ['step', *(f'x{i + 1}' for i in range(n)), *(f'u{i + 1}' for i in range(m))]


def write_csv(path: str | Path, xs: Array, us: Array, steps: NDArray[np.int64] | None = None,
              ) -> None:
    """Write pairs ``(x_k, u_k)`` as CSV with :func:`csv_header`; floats round-trip exactly."""
    n, m = xs.shape[1], us.shape[1]
    labels = np.arange(xs.shape[0]) if steps is None else steps
    with Path(path).open('w', newline='', encoding='utf-8') as fh:
        writer = csv.writer(fh)
        writer.writerow(csv_header(n, m))
        for k, x, u in zip(labels, xs, us, strict=True):
            writer.writerow([int(k), *(repr(float(v)) for v in x), *(repr(float(v)) for v in u)])


class SkippedRow(NamedTuple):
    """A row :func:`read_csv` skipped: its line number, step label and why."""

    line: int
    step: int
    reason: str  # 'non_finite' | 'absurd_magnitude' | 'duplicate_step' | 'step_backwards'


def value_fault(values: Array) -> str | None:
    """Why ``values`` cannot be a sample (``'non_finite'``, ``'absurd_magnitude'``), or None."""
    if not np.isfinite(values).all():
        return 'non_finite'
    if values.size and float(np.abs(values).max()) > MAX_MAGNITUDE:
        return 'absurd_magnitude'
    return None


def read_csv(path: str | Path, n: int, m: int, skipped: list[SkippedRow] | None = None,
             ) -> tuple[NDArray[np.int64], Array, Array]:
    """Read a trajectory CSV written by :func:`write_csv` (or by hand, same header).

    Parameters
    ----------
    path : str or Path
    n, m : int
        State and control dimensions.
    skipped : list, optional
        Rows with bad values (NaN, Inf, magnitude above :data:`MAX_MAGNITUDE`), and rows
        whose step is not after the previous row's (``duplicate_step``,
        ``step_backwards``), are left out and appended here as :class:`SkippedRow`;
        without it they are refused.

    Returns
    -------
    steps : ndarray of int (K,)
    xs : ndarray (K, n)
    us : ndarray (K, m)

    Raises
    ------
    DataError
        Unreadable file, wrong header for (n, m), a row that is not numbers, or (without
        ``skipped``) a row with bad values; the message names the file and line.
    """
    where = str(path)
    try:
        with Path(path).open(newline='', encoding='utf-8-sig') as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as exc:
        msg = f'{where}: cannot read ({exc})'
        raise DataError(msg) from None
    expected = csv_header(n, m)
    if not rows or [c.strip() for c in rows[0]] != expected:
        got = ','.join(rows[0]) if rows else '(empty file)'
        msg = f"{where}: header must be '{','.join(expected)}' for n={n}, m={m}; got '{got}'"
        raise DataError(msg)
    steps: list[int] = []
    values = []
    for line, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        if len(row) != len(expected):
            msg = f'{where}:{line}: expected {len(expected)} columns, got {len(row)}'
            raise DataError(msg)
        try:
            step = int(row[0])
            vals = [float(c) for c in row[1:]]
        except ValueError:
            msg = f'{where}:{line}: not a number in {row!r}'
            raise DataError(msg) from None
        if abs(step) > MAX_STEP:
            msg = f'{where}:{line}: step {row[0][:30]} is beyond ±2^62'
            raise DataError(msg)
        fault = value_fault(np.array(vals, dtype=float))
        if fault is None and steps and step <= steps[-1]:
            fault = 'duplicate_step' if step == steps[-1] else 'step_backwards'
        if fault is not None:
            if skipped is None:
                what = {'non_finite': 'has NaN or Inf',
                        'absurd_magnitude': f'has a magnitude above {MAX_MAGNITUDE:g}',
                        'duplicate_step': 'repeats the previous step',
                        'step_backwards': f'is before the previous step {steps[-1]}',
                        }[fault]
                msg = f'{where}:{line}: step {step} {what} ({fault})'
                raise DataError(msg)
            skipped.append(SkippedRow(line, step, fault))
            continue
        steps.append(step)
        values.append(vals)
    arr = np.array(values, dtype=float).reshape(-1, n + m)
    return np.array(steps, dtype=np.int64), arr[:, :n], arr[:, n:]
