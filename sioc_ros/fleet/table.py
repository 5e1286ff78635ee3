"""The results table of ``sioc fleet``: Parquet (pyarrow) or CSV, and its journal.

One row per recording (:data:`COLUMNS`). While a job runs, each finished row is
appended to the *journal* ``RESULTS.journal`` (JSON lines, flushed row by row), so a job
that is killed keeps every finished row; the table itself is written (atomically) at the
end, with the pooling columns, and the journal removed. A rerun reads both.
"""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from collections.abc import Iterable

__all__ = ['COLUMNS', 'FORMATS', 'Journal', 'read_previous', 'read_table', 'write_table']

#: Table formats.
FORMATS = ('parquet', 'csv')

#: Column → type: ``str``, ``int``, ``float``, ``bool`` or ``list`` (of float).
COLUMNS: dict[str, str] = {
    'path': 'str',                # absolute path of the recording
    'size': 'int',                # bytes (a rosbag2 directory: its files)
    'mtime_ns': 'int',            # latest modification time (ns)
    'kind': 'str',                # bag | csv | missing
    'method': 'str',              # estimator.method used
    'error': 'str',               # why the recording failed; empty (null) when it did not
    'weights': 'list',            # final estimate q̂ (the last identification's)
    'std': 'list',                # its standard errors (0 for a known element)
    'covariance': 'list',         # its covariance, n_f × n_f row-major
    'final_step': 'int',          # step of that identification
    'certified': 'bool',          # the identification passed the certificate
    'reason': 'str',              # the record's reason
    'identifications': 'int',     # records with identified = true
    'pairs': 'int',               # records (pairs that reached the estimator)
    'skipped': 'int',             # records with action = skip (eq. 18)
    'bad_input': 'int',           # rows / messages dropped, pairs refused
    'missing_steps': 'int',       # bag: missing steps detected
    'warning': 'str',             # the sioc: warning: line(s) of the recording
    'wall_s': 'float',            # seconds the recording took in its worker
    'worker': 'str',              # host:pid of the worker
    'finished': 'str',            # UTC time the row was made
    'pooled': 'bool',             # entered the pooled estimate
    'pool_note': 'str',           # why not, when not
    'mahalanobis': 'float',       # leave-one-out distance from the pool of the others
    'p_value': 'float',           # P(chi2_r >= distance^2)
    'differs': 'bool',            # p_value < level / K
}


def _arrow_type(kind: str) -> Any:
    import pyarrow as pa  # noqa: PLC0415 - the fleet extra

    return {'str': pa.string(), 'int': pa.int64(), 'float': pa.float64(),
            'bool': pa.bool_(), 'list': pa.list_(pa.float64())}[kind]


def write_table(path: str | Path, rows: list[dict[str, Any]], fmt: str = 'parquet') -> None:
    """Write ``rows`` (missing columns null) to ``path``: written beside it, then renamed."""
    target = Path(path)
    tmp = target.with_name(f'.{target.name}.tmp')
    if fmt == 'parquet':
        import pyarrow as pa  # noqa: PLC0415
        import pyarrow.parquet as pq  # noqa: PLC0415

        schema = pa.schema([(name, _arrow_type(kind)) for name, kind in COLUMNS.items()])
        table = pa.Table.from_pylist([{c: row.get(c) for c in COLUMNS} for row in rows],
                                     schema=schema)
        pq.write_table(table, tmp)
    elif fmt == 'csv':
        with tmp.open('w', newline='') as fh:
            writer = csv.writer(fh)
            writer.writerow(COLUMNS)
            writer.writerows([_csv_cell(row.get(c), k) for c, k in COLUMNS.items()]
                             for row in rows)
    else:
        msg = f'unknown format {fmt!r}; expected one of {", ".join(FORMATS)}'
        raise ValueError(msg)
    os.replace(tmp, target)


def _csv_cell(value: Any, kind: str) -> str:
    if value is None:
        return ''
    if kind == 'list':
        return json.dumps(value)
    if kind == 'float':
        return repr(float(value))  # round-trips exactly
    if kind == 'bool':
        return 'true' if value else 'false'
    return str(value)


def _csv_value(text: str, kind: str) -> Any:
    if text == '':
        return None
    if kind == 'list':
        return [float(v) for v in json.loads(text)]
    if kind == 'int':
        return int(text)
    if kind == 'float':
        return float(text)
    if kind == 'bool':
        return text == 'true'
    return text


def read_table(path: str | Path, fmt: str = 'parquet') -> list[dict[str, Any]]:
    """The rows of a table :func:`write_table` wrote."""
    if fmt == 'parquet':
        import pyarrow.parquet as pq  # noqa: PLC0415

        rows: list[dict[str, Any]] = pq.read_table(path).to_pylist()
        return rows
    with Path(path).open(newline='') as fh:
        return [{c: _csv_value(v, COLUMNS.get(c, 'str')) for c, v in row.items()}
                for row in csv.DictReader(fh)]


class Journal:
    """Finished rows appended as JSON lines to ``RESULTS.journal``, flushed one by one."""

    def __init__(self, results: str | Path) -> None:
        results = Path(results)
        self.path = results.with_name(results.name + '.journal')
        self._fh: Any = None

    def rows(self) -> list[dict[str, Any]]:
        """The rows written so far (a last line cut by a kill is ignored)."""
        if not self.path.exists():
            return []
        rows = []
        for line in self.path.read_text().splitlines():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                continue
        return rows

    def append(self, row: dict[str, Any]) -> None:
        """Append one row and flush it to the file."""
        if self._fh is None:
            self._fh = self.path.open('a')
        self._fh.write(json.dumps(_jsonable(row)) + '\n')
        self._fh.flush()

    def close(self) -> None:
        """Close the file (the rows stay)."""
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def remove(self) -> None:
        """Close and delete the journal (its rows are in the table)."""
        self.close()
        self.path.unlink(missing_ok=True)


def _jsonable(row: dict[str, Any]) -> dict[str, Any]:
    return {key: None if isinstance(value, float) and not math.isfinite(value) else value
            for key, value in row.items()}


def read_previous(results: str | Path, fmt: str) -> dict[tuple[str, int, int], dict[str, Any]]:
    """Rows of an earlier run with this ``results``: its table, then its journal.

    Keyed by ``(path, size, mtime_ns)``; a journal row replaces a table row of the same
    key (it is newer).
    """
    rows: Iterable[dict[str, Any]] = []
    if Path(results).exists():
        rows = read_table(results, fmt)
    found = {}
    for row in [*rows, *Journal(results).rows()]:
        found[(str(row['path']), int(row['size']), int(row['mtime_ns']))] = row
    return found
