"""Median µs per ``SIOC.update``: ``rows`` vs ``paper`` at paper size, and n=50, m=10.

Usage::

    .venv/bin/python benchmarks/bench_core.py [--pairs 3000] [--json OUT]

Each update is timed on its own (``perf_counter_ns``); the table gives the median and
the 90th percentile over a stream of LQR episodes (new random x0 every 40 steps, as a
re-exciting robot would give). ``rows`` and ``paper`` are timed in the same run,
alternating blocks, so their ratio is not skewed by the machine's load drifting.
Targets: rows ≤ 15 µs, ≥ 7× faster than paper; ≤ 1 ms at n=50, m=10.
"""

from __future__ import annotations

import os

# One BLAS thread, as benchmarks/compare.py: a multi-threaded BLAS on a shared 2-core
# machine makes the n = 50 updates slower and erratic.
for _var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_var, '1')

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from sioc_core import SIOC, LinearModel, Normalization  # noqa: E402
from sioc_core.paper import config_path  # noqa: E402
from sioc_core.problem import load_problem  # noqa: E402
from sioc_core.simulate import dlqr_gain, simulate_lqr  # noqa: E402


def episodes(model: LinearModel, q: np.ndarray, pairs: int, seed: int | np.random.Generator,
             length: int = 40) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """LQR pairs from episodes of ``length`` steps, each from a random x0 (``seed``: or a
    generator, which goes on)."""
    rng = np.random.default_rng(seed)
    gain = dlqr_gain(model, q)
    xs, us, steps = [], [], []
    k = 0
    while k < pairs:
        x, u = simulate_lqr(model, gain, rng.normal(size=model.n), length)
        xs.append(x)
        us.append(u)
        steps.append(np.arange(k, k + length) + len(steps))  # a hole between episodes
        k += length
    return (np.concatenate(xs)[:pairs], np.concatenate(us)[:pairs],
            np.concatenate(steps)[:pairs])


def time_updates(est: SIOC, xs: np.ndarray, us: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """Wall time of each ``update`` in µs (sequence breaks are not timed)."""
    out = np.empty(xs.shape[0])
    last = None
    clock = time.perf_counter_ns
    for i in range(xs.shape[0]):
        if last is not None and steps[i] != last + 1:
            est.break_sequence()
        x, u = xs[i], us[i]
        t0 = clock()
        est.update(x, u)
        out[i] = (clock() - t0) * 1e-3
        last = steps[i]
    return out


def random_stable(n: int, m: int, seed: int) -> LinearModel:
    """A random stable (spectral radius 0.95) ``x⁺ = A x + B u``."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    A *= 0.95 / max(abs(np.linalg.eigvals(A)))
    return LinearModel(A, rng.normal(size=(n, m)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--pairs', type=int, default=3000)
    parser.add_argument('--blocks', type=int, default=5, help='alternating timing blocks')
    parser.add_argument('--json', metavar='OUT')
    args = parser.parse_args()

    problem = load_problem(config_path('sim1'))
    model = problem.linear
    assert model is not None
    q = problem.demo().q_true
    xs, us, steps = episodes(model, q, args.pairs, seed=1)
    times: dict[str, list[np.ndarray]] = {'rows': [], 'paper': []}
    for _ in range(args.blocks):
        for method in ('rows', 'paper'):
            est = problem.estimator(method)
            times[method].append(time_updates(est, xs, us, steps))

    big = random_stable(50, 10, seed=2)
    qb = np.ones(big.n_f)
    xb, ub, sb = episodes(big, qb, max(args.pairs // 10, 200), seed=3, length=60)
    est = SIOC(big, Normalization(index=big.n_f - 1))
    times['n50_m10'] = [time_updates(est, xb, ub, sb)]

    rows = []
    med = {}
    for name, blocks in times.items():
        allt = np.concatenate(blocks)
        med[name] = float(np.median(allt))
        rows.append((name, med[name], float(np.percentile(allt, 90)), allt.size))
    print(f"{'case':<10} {'median µs':>10} {'p90 µs':>10} {'updates':>8}")
    for name, m50, p90, count in rows:
        print(f'{name:<10} {m50:>10.1f} {p90:>10.1f} {count:>8}')
    ratio = med['paper'] / med['rows']
    print(f'paper / rows = {ratio:.1f}x   (targets: rows <= 15 us, ratio >= 7, '
          f'n50_m10 <= 1000 us)')
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as fh:
            json.dump({'rows_us': med['rows'], 'paper_us': med['paper'],
                       'n50_m10_us': med['n50_m10'], 'paper_over_rows': ratio}, fh, indent=2)


if __name__ == '__main__':
    main()
