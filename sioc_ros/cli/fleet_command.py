"""``sioc fleet``: the argument parser and exit codes (the job is :mod:`sioc_ros.fleet`).

Exit codes: 0 every recording was estimated; 3 one or more recordings failed (their rows
say why in ``error``; the others and the pooled estimate are there all the same); 2 the
job could not start (bad problem file or option, no recording, no Dask, no scheduler);
130 / 143 interrupted (the finished rows are kept in ``RESULTS.journal``: rerun to go on).
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from sioc_ros.cli.args import add_allow_code, positive

if TYPE_CHECKING:
    from sioc_ros.cli.args import Subparsers

__all__ = ['FAILED', 'add_fleet_parser']

#: Exit code when one or more recordings failed.
FAILED = 3


def _level(text: str) -> float:
    value = positive(text)
    if not value < 1.0:
        msg = f'must be in (0, 1), got {text}'
        raise argparse.ArgumentTypeError(msg)
    return value


def _run(args: argparse.Namespace) -> int:
    from sioc_ros.fleet.run import FleetOptions, run_fleet, summary  # noqa: PLC0415

    bag_options = {k: v for k, v in (('state_topic', args.state_topic),
                                     ('control_topic', args.control_topic)) if v}
    opts = FleetOptions(
        config=args.config, inputs=args.inputs, out=args.out, fmt=args.format,
        method=args.method, bag_options=bag_options, workers=args.workers,
        scheduler=args.scheduler,
        dashboard=None if args.dashboard == 'none' else args.dashboard,
        timeout=None if args.timeout == 0 else args.timeout, level=args.level,
        retry_errors=args.retry_errors, plot=args.plot,
        progress=False if args.no_progress else None, allow_code=args.allow_code)
    result = run_fleet(opts)
    sys.stdout.write(summary(result, args.out))
    return FAILED if result.failed else 0


def add_fleet_parser(subparsers: Subparsers) -> argparse.ArgumentParser:
    """Add ``sioc fleet`` to the ``sioc`` parser (Dask is imported only when it runs)."""
    p = subparsers.add_parser(
        'fleet', help='estimate many recordings on Dask, pool them, find the odd ones',
        description='Run every recording of INPUTS through the pipeline of sioc estimate on '
                    'a Dask cluster (an embedded one by default), write one row per '
                    'recording, pool the estimates and test one cost for all.',
        epilog='exit codes: 0 all estimated; 3 some recordings failed (error column); 2 the '
               'job could not start; 130/143 interrupted (rerun with the same --out to go '
               'on). See docs/fleet.md.')
    p.add_argument('config', help='problem file (the same for every recording)')
    p.add_argument('inputs', nargs='+', metavar='INPUT',
                   help='bags, CSVs, directories (searched for bags and .csv/.mcap/.db3) '
                        "or quoted globs ('runs/**/*.mcap')")
    p.add_argument('--out', required=True, metavar='RESULTS',
                   help='results table; a rerun with the same file skips the recordings '
                        'it holds (same path, size, mtime)')
    p.add_argument('--format', choices=('parquet', 'csv'), default='parquet')
    p.add_argument('--method', help='override estimator.method')
    p.add_argument('--state-topic', help='bags: topic of the states')
    p.add_argument('--control-topic', help='bags: topic of the controls')
    p.add_argument('--workers', type=int, metavar='N',
                   help='worker processes of the embedded cluster (default one per core)')
    p.add_argument('--scheduler', metavar='ADDRESS',
                   help='run on an existing Dask cluster (tcp://HOST:8786) instead')
    p.add_argument('--dashboard', default='127.0.0.1:8787', metavar='HOST:PORT',
                   help="embedded cluster's dashboard address, or 'none' (default "
                        '127.0.0.1:8787)')
    p.add_argument('--timeout', type=float, default=600.0, metavar='S',
                   help='seconds per recording before it is an error row (0: none; '
                        'default 600)')
    p.add_argument('--level', type=_level, default=0.01,
                   help='significance level of the pooled tests (default 0.01)')
    p.add_argument('--retry-errors', action='store_true',
                   help='also rerun the recordings whose earlier row is an error')
    p.add_argument('--plot', metavar='PNG', help='figure: weights per recording, pooled band')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    add_allow_code(p)
    p.set_defaults(run=_run)
    return p
