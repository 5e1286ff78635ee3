"""Where the noisy estimator spends its time: per-pair medians and a cProfile, in one run.

Usage::

    .venv/bin/python benchmarks/profile_noisy.py [--pairs 400] [--repeat 3] [--top 15]
                                                 [--cases ur5,sim1] [--no-profile]

Data, as issue 21:

- ``ur5``: config/ur5.yaml with ``noise: {state_std: 1e-4, control_std: 1e-3}``, ``--pairs``
  optimal pairs from ``demo.x0`` (one Crocoddyl FDDP episode, as ``sioc simulate --steps``)
  plus that noise (seed ``demo.seed``, the states' noise drawn first);
- ``sim1``: config/sim1.yaml with the noise section of docs/noise.md, the same way.

Methods, timed per update (``perf_counter_ns`` around ``update``), interleaved: each of
``--repeat`` rounds runs every method once over the pairs with a fresh estimator, so load
on the machine hits them alike; medians and means pool the rounds:

- ``rows``: the exact estimator;
- ``noisy``: ``NoisyPMP`` (its ``Taylor.prepare`` takes :func:`sioc_core.hamiltonian.slopes`,
  a URDF model's structured ``jacobian_slopes``).

Then a cProfile of one pass of each noisy method per case: the top ``--top`` functions by cumulative
and by total (own) time. BLAS pinned to one thread.
"""

from __future__ import annotations

import os

for _var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_var, '1')

import argparse  # noqa: E402
import cProfile  # noqa: E402
import io  # noqa: E402
import pstats  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from sioc_core.problem import Problem, load_problem  # noqa: E402
from sioc_ros.pipeline.demo_data import clean_run, measurement_stds  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
NOISE = {'ur5': '{state_std: 1.0e-4, control_std: 1.0e-3}',
         'sim1': '{state_std: [2.2e-3, 1.7e-4, 2.0e-3], control_std: [2.4e-3, 3.6e-3]}'}
CONFIG = {'ur5': 'config/ur5.yaml', 'sim1': 'config/sim1.yaml'}


def problem_with_noise(case: str) -> Problem:
    """The case's config with its ``noise`` section appended (as docs/noise.md does)."""
    text = (ROOT / CONFIG[case]).read_text(encoding='utf-8')
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f'{case}.yaml'
        path.write_text(text.rstrip('\n') + f'\n    noise: {NOISE[case]}\n', encoding='utf-8')
        return load_problem(path)


def data(problem: Problem, pairs: int) -> tuple[np.ndarray, np.ndarray]:
    """``pairs`` noisy pairs from ``demo.x0``, as ``sioc simulate --steps pairs``."""
    demo = problem.demo()
    xs, us, _end = clean_run(problem, demo.x0, pairs)
    sx, su = measurement_stds(problem)
    rng = np.random.default_rng(demo.seed)
    return xs + rng.normal(0.0, sx, xs.shape), us + rng.normal(0.0, su, us.shape)


def run(problem: Problem, method: str, xs: np.ndarray, us: np.ndarray
        ) -> tuple[np.ndarray, np.ndarray | None]:
    """µs of each update and the last published weights."""
    est = problem.estimator(method)
    out = np.empty(xs.shape[0])
    clock = time.perf_counter_ns
    last = None
    for i in range(xs.shape[0]):
        t0 = clock()
        rec = est.update(xs[i], us[i])
        out[i] = (clock() - t0) * 1e-3
        if rec.weights is not None:
            last = np.asarray(rec.weights, dtype=float)
    return out, last


def profile(problem: Problem, xs: np.ndarray, us: np.ndarray, top: int) -> str:
    """cProfile of one ``noisy`` pass: top functions by cumulative and by own time."""
    prof = cProfile.Profile()
    est = problem.estimator('noisy')
    prof.enable()
    for i in range(xs.shape[0]):
        est.update(xs[i], us[i])
    prof.disable()
    buf = io.StringIO()
    stats = pstats.Stats(prof, stream=buf).strip_dirs()
    for key in ('cumulative', 'tottime'):
        buf.write(f'--- by {key}\n')
        stats.sort_stats(key).print_stats(top)
    return buf.getvalue()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--pairs', type=int, default=400)
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--top', type=int, default=15)
    parser.add_argument('--cases', default='ur5,sim1')
    parser.add_argument('--no-profile', action='store_true')
    args = parser.parse_args()
    cases = args.cases.split(',')
    setups = {}
    for case in cases:
        problem = problem_with_noise(case)
        setups[case] = (problem, *data(problem, args.pairs))
    methods = {c: ['rows', 'noisy'] for c in cases}
    times: dict[tuple[str, str], list[np.ndarray]] = {}
    finals: dict[tuple[str, str], np.ndarray | None] = {}
    for _round in range(args.repeat):
        for case in cases:
            problem, xs, us = setups[case]
            for method in methods[case]:
                t, finals[case, method] = run(problem, method, xs, us)
                times.setdefault((case, method), []).append(t)
    print(f'{"case":6} {"method":13} {"median µs":>10} {"mean µs":>9} {"p90 µs":>9} '
          f'{"/rows":>6}')
    for case in cases:
        base = float(np.median(np.concatenate(times[case, 'rows'])))
        for method in methods[case]:
            t = np.concatenate(times[case, method])
            med = float(np.median(t))
            print(f'{case:6} {method:13} {med:10.1f} {t.mean():9.1f} '
                  f'{np.percentile(t, 90):9.1f} {med / base:6.2f}')
    if not args.no_profile:
        for case in cases:
            problem, xs, us = setups[case]
            print(f'\n=== cProfile, noisy, {case} ({xs.shape[0]} pairs)')
            print(profile(problem, xs, us, args.top))


if __name__ == '__main__':
    main()
