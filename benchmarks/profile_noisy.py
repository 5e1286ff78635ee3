"""Where the noisy estimator spends its time: per-pair medians and a cProfile, in one run.

Usage::

    .venv/bin/python benchmarks/profile_noisy.py [--pairs 400] [--repeat 3] [--top 15]
                                                 [--cases ur5,sim1,n6,n50] [--no-profile]

Data, as issue 21:

- ``ur5``: config/ur5.yaml with ``noise: {state_std: 1e-4, control_std: 1e-3}``, ``--pairs``
  optimal pairs from ``demo.x0`` (one Crocoddyl FDDP episode, as ``sioc simulate --steps``)
  plus that noise (seed ``demo.seed``, the states' noise drawn first);
- ``sim1``: config/sim1.yaml with the noise section of docs/noise.md, the same way;
- ``nN`` (``n6``, ``n50``): a random stable system with n = N, m = 2
  (``sioc_core.simulate.random_system(1000 + N, n=N)``), LQR episodes of 40 pairs from
  random x0 (a sequence break between them), noise 1e-3 times the clean data's std per
  coordinate (as the ``timing`` section of ``benchmarks/noisy_quick.py``); ``rows`` is
  :class:`sioc_core.SIOC` and ``noisy`` :class:`~sioc_core.noisy.NoisyPMP` on them.

Methods, timed per update (``perf_counter_ns`` around ``update``, and the thread's CPU
time, ``thread_time_ns``, which a busy machine's waits do not inflate), interleaved: each of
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
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from sioc_core import SIOC, LinearModel, Normalization  # noqa: E402
from sioc_core.noisy import NoisyPMP  # noqa: E402
from sioc_core.problem import Problem, load_problem  # noqa: E402
from sioc_core.simulate import dlqr_gain, random_system, simulate_lqr  # noqa: E402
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


class Case:
    """A case's pairs (with step labels: a gap is a sequence break) and its estimators."""

    def __init__(self, name: str, pairs: int) -> None:
        self.name = name
        self.problem: Problem | None = None
        if name in CONFIG:
            self.problem = problem_with_noise(name)
            self.xs, self.us = data(self.problem, pairs)
            self.steps = np.arange(pairs)
            return
        n = int(name[1:])
        self.model, q, _x0 = random_system(1000 + n, n=n, m=2)
        rng = np.random.default_rng(7)
        gain = dlqr_gain(self.model, q)
        xs, us, steps, k = [], [], [], 0
        while k < pairs:
            x, u = simulate_lqr(self.model, gain, rng.normal(size=n), 40)
            xs.append(x)
            us.append(u)
            steps.append(np.arange(k, k + 40) + len(steps))  # a hole between episodes
            k += 40
        X, U = np.concatenate(xs)[:pairs], np.concatenate(us)[:pairs]
        self.steps = np.concatenate(steps)[:pairs]
        self.sx, self.su = 1e-3 * X.std(axis=0), 1e-3 * U.std(axis=0)
        self.xs = X + rng.normal(size=X.shape) * self.sx
        self.us = U + rng.normal(size=U.shape) * self.su

    def estimator(self, method: str) -> Any:
        """A fresh ``rows`` or ``noisy`` estimator."""
        if self.problem is not None:
            return self.problem.estimator(method)
        model: LinearModel = self.model
        norm = Normalization(index=model.n_f - 1)
        if method == 'rows':
            return SIOC(model, norm)
        return NoisyPMP(model, norm, state_std=self.sx, control_std=self.su)

    def feed(self, est: Any, i: int) -> Any:
        """Pair ``i`` into ``est`` (a break first after a gap)."""
        if i and self.steps[i] != self.steps[i - 1] + 1:
            est.break_sequence()
        return est.update(self.xs[i], self.us[i])


def run(case: Case, method: str) -> tuple[np.ndarray, np.ndarray]:
    """Wall and CPU µs of each update."""
    est = case.estimator(method)
    k = case.xs.shape[0]
    wall, cpu = np.empty(k), np.empty(k)
    clock, thread = time.perf_counter_ns, time.thread_time_ns
    for i in range(k):
        c0, t0 = thread(), clock()
        case.feed(est, i)
        wall[i], cpu[i] = (clock() - t0) * 1e-3, (thread() - c0) * 1e-3
    return wall, cpu


def profile(case: Case, top: int) -> str:
    """cProfile of one ``noisy`` pass: top functions by cumulative and by own time."""
    prof = cProfile.Profile()
    est = case.estimator('noisy')
    prof.enable()
    for i in range(case.xs.shape[0]):
        case.feed(est, i)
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
    parser.add_argument('--cases', default='ur5,sim1,n6,n50')
    parser.add_argument('--no-profile', action='store_true')
    args = parser.parse_args()
    cases = {name: Case(name, args.pairs) for name in args.cases.split(',')}
    methods = ('rows', 'noisy')
    times: dict[tuple[str, str], list[tuple[np.ndarray, np.ndarray]]] = {}
    for _round in range(args.repeat):
        for name, case in cases.items():
            for method in methods:
                times.setdefault((name, method), []).append(run(case, method))
    print(f'{"case":6} {"method":6} {"median µs":>10} {"mean µs":>9} {"p90 µs":>9} '
          f'{"/rows":>6} {"CPU median µs":>13} {"CPU mean µs":>11} {"CPU /rows":>9}')
    for name in cases:
        base = [float(np.median(np.concatenate([t[j] for t in times[name, 'rows']])))
                for j in (0, 1)]
        for method in methods:
            wall = np.concatenate([t[0] for t in times[name, method]])
            cpu = np.concatenate([t[1] for t in times[name, method]])
            med, cmed = float(np.median(wall)), float(np.median(cpu))
            print(f'{name:6} {method:6} {med:10.1f} {wall.mean():9.1f} '
                  f'{np.percentile(wall, 90):9.1f} {med / base[0]:6.2f} {cmed:13.1f} '
                  f'{cpu.mean():11.1f} {cmed / base[1]:9.2f}')
    if not args.no_profile:
        for name, case in cases.items():
            print(f'\n=== cProfile, noisy, {name} ({case.xs.shape[0]} pairs)')
            print(profile(case, args.top))

if __name__ == '__main__':
    main()
