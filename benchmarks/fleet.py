"""``sioc fleet`` throughput: 1 and 2 Dask workers against a loop of ``sioc estimate`` processes.

Usage (the cluster binds 127.0.0.1; run it in the private network namespace)::

    . scripts/rosenv.sh
    in_netns .venv/bin/python benchmarks/fleet.py [--count 200] [--loop 30] [--repeat R]
                                                  [--quick]

One run: :func:`sioc_ros.fleet.synthetic.make_fleet` writes ``--count`` good noisy sim-1
recordings (50 pairs, a quarter of them ``.mcap`` bags, the rest CSVs; the ``noisy``
estimator), then

- ``fleet, N workers``: :func:`sioc_ros.fleet.run.run_fleet` on a fresh LocalCluster of N
  worker processes (one thread each) over all of them, N = 1 then 2 — recordings per
  second over the whole job (cluster start included) and over the tasks alone (first
  submission to last row);
- ``process loop``: ``sioc estimate CONFIG --data FILE`` as one process per file, in
  sequence, over the first ``--loop`` recordings (the shell loop a team would write).

Targets (2 cores): 2 workers ≥ 1.7× one worker (tasks), and the 2-worker job (cluster start
included) ≥ 3× the process loop. The load average is printed before and after: on a busy
machine 2 workers do not get 2 cores. ``--quick``: 60 recordings, a loop of 12.
"""

from __future__ import annotations

import argparse
import io
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sioc_ros.fleet.run import FleetOptions, run_fleet
from sioc_ros.fleet.synthetic import make_fleet

TARGET_WORKERS = 1.7
TARGET_LOOP = 3.0


def _fleet(config: Path, root: Path, workers: int, out: Path) -> tuple[float, float]:
    """Rates (recordings/s) of one job: whole job, tasks alone."""
    opts = FleetOptions(str(config), [str(root)], str(out), workers=workers, dashboard=None,
                        progress=False)
    start = time.perf_counter()
    result = run_fleet(opts, io.StringIO())
    wall = time.perf_counter() - start
    if result.failed:
        msg = f'{result.failed} recordings failed'
        raise SystemExit(msg)
    return result.ran / wall, result.ran / result.run_seconds


def _loop(config: Path, files: list[Path]) -> float:
    sioc = shutil.which('sioc') or str(Path(sys.executable).parent / 'sioc')
    start = time.perf_counter()
    for path in files:
        subprocess.run([sioc, 'estimate', str(config), '--data', str(path)], check=True,
                       stdout=subprocess.DEVNULL)
    return len(files) / (time.perf_counter() - start)


def main() -> int:
    """Run the benchmark and print its table (one run)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--count', type=int, default=200, help='recordings (default 200)')
    parser.add_argument('--loop', type=int, default=30,
                        help='recordings timed in the process loop (default 30)')
    parser.add_argument('--repeat', type=int, default=1,
                        help='interleaved repetitions, medians reported (default 1)')
    parser.add_argument('--quick', action='store_true', help='60 recordings, a loop of 12')
    args = parser.parse_args()
    count, loop = (60, 12) if args.quick else (args.count, args.loop)
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix='sioc-fleet-bench-') as tmp:
        root = Path(tmp) / 'recordings'
        t0 = time.perf_counter()
        fleet = make_fleet(root, count=count, corrupt=0, odd=0, steps=50)
        made = time.perf_counter() - t0
        ones, twos, loops = [], [], []
        for r in range(args.repeat):  # interleaved, so that a change of load hits both
            ones.append(_fleet(fleet.config, root, 1, Path(tmp) / f'one{r}.parquet'))
            twos.append(_fleet(fleet.config, root, 2, Path(tmp) / f'two{r}.parquet'))
            loops.append(_loop(fleet.config, fleet.all[:loop]))
        one = (statistics.median(v[0] for v in ones), statistics.median(v[1] for v in ones))
        two = (statistics.median(v[0] for v in twos), statistics.median(v[1] for v in twos))
        procs = statistics.median(loops)
    load1 = os.getloadavg()
    print(f'sioc fleet benchmark: {count} recordings (50 pairs, noisy sim 1, '
          f'{args.repeat} repetition(s), medians; '
          f'{sum(p.suffix == ".mcap" for p in fleet.all)} bags), written in {made:.1f} s; '
          f'{os.cpu_count()} cores')
    print(f'load average before {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}, '
          f'after {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}')
    print(f"{'':28} {'rec/s (job)':>12} {'rec/s (tasks)':>14}")
    print(f"{'fleet, 1 worker':28} {one[0]:12.2f} {one[1]:14.2f}")
    print(f"{'fleet, 2 workers':28} {two[0]:12.2f} {two[1]:14.2f}")
    print(f"{f'process loop ({loop} files)':28} {procs:12.2f}")
    workers = two[1] / one[1]
    job = two[0] / procs
    print(f'2 workers / 1 worker (tasks): {workers:.2f}x (target >= {TARGET_WORKERS}x: '
          f"{'met' if workers >= TARGET_WORKERS else 'NOT met'})")
    print(f'2-worker job / process loop: {job:.2f}x (target >= {TARGET_LOOP}x: '
          f"{'met' if job >= TARGET_LOOP else 'NOT met'})")
    return 0


if __name__ == '__main__':
    sys.exit(main())
