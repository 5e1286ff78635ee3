"""Message loss: identifications, and how many are wrong and certified, period given or learned.

Usage::

    .venv/bin/python benchmarks/loss.py [--streams 200] [--bags 1000] [--json OUT]

Everything runs through the node's message handling
(:class:`sioc_ros.pipeline.live.LiveEstimator`, ROS-free; ``sioc estimate --data BAG``
feeds a bag's messages to the same object), on noise-free sim 1 data at 50 Hz stamps.

- **report**: the lossy bag of the report: 12 episodes × 30 steps (random x0, 3 silent
  sample times between episodes), 10 % of the pairs lost and 3 % of the single
  messages; ``--bags`` of them.
- **per message**: ``--streams`` streams of 4 episodes × 50 steps, each state and each
  control lost independently with probability ``p``.

``learned`` is the step clock of :mod:`sioc_core.pairing` (a learned period trusted
only once confirmed); ``before`` is the rule it replaced (the first stamp difference
trusted as the period until a smaller one arrives, a window of 15), kept here to
measure the change. ``wrong`` means a relative error above 1e-4. ``first id`` is the
median step of each stream's first identification and, in brackets, the median number
of pairs received when it was published.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
from collections import deque
from typing import Any

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
os.environ.setdefault('OMP_NUM_THREADS', '1')
os.environ.setdefault('MKL_NUM_THREADS', '1')

import numpy as np

from sioc_core.pairing import Pair, StepClock
from sioc_core.paper import config_path
from sioc_core.problem import Problem, load_problem
from sioc_core.simulate import dlqr_gain, simulate_lqr
from sioc_ros.pipeline.live import InputSettings, LiveEstimator

PERIOD_NS = 20_000_000
HOLE = 3


class BeforeClock(StepClock):
    """The replaced rule: the first difference is the period until a smaller one arrives."""

    def __init__(self, gap_factor: float = 1.5) -> None:
        super().__init__(None, gap_factor)
        self._old: deque[int] = deque(maxlen=15)

    def push(self, pair: Pair) -> list[tuple[Pair, bool]]:
        last, self._last = self._last, pair.stamp
        if last is None:
            return [(pair, False)]
        diff = pair.stamp - last
        if diff > 0:
            self._old.append(diff)
        limit = self.gap_factor * min(self._old)
        period = statistics.median(d for d in self._old if d <= limit)
        self._learned = float(period)
        if diff > self.gap_factor * period:
            self.gaps += 1
            return [(pair, False)]
        return [(pair, True)]


def streams_of(kind: str, count: int, loss: float, problem: Problem) -> Any:
    """Per stream: a list of (stamp, x or None, u or None) messages in arrival order."""
    model = problem.linear
    assert model is not None
    gain = dlqr_gain(model, problem.demo().q_true)
    episodes, steps = (12, 30) if kind == 'report' else (4, 50)
    for seed in range(count):
        rng = np.random.default_rng(seed)
        out, k = [], 0
        for _ in range(episodes):
            xs, us = simulate_lqr(model, gain, rng.normal(size=model.n), steps, problem.box)
            for x, u in zip(xs, us, strict=True):
                stamp = k * PERIOD_NS
                k += 1
                if kind == 'report':
                    if rng.random() < 0.10:
                        continue
                    keep_x, keep_u = rng.random() >= 0.03, rng.random() >= 0.03
                else:
                    keep_x, keep_u = rng.random() >= loss, rng.random() >= loss
                out.append((stamp, x if keep_x else None, u if keep_u else None))
            k += HOLE
        yield out


def run(problem: Problem, kind: str, count: int, loss: float, clock: str,
        confirm: int | None = None) -> dict[str, Any]:
    q = problem.demo().q_true
    settings = InputSettings.from_params(problem.params)
    if clock == 'given':
        settings = dataclasses.replace(settings, period=PERIOD_NS * 1e-9)
    out: dict[str, Any] = {'streams': count, 'pairs': 0, 'identified': 0, 'certified': 0,
                           'wrong': 0, 'wrong_certified': 0, 'wrong_certified_streams': 0}
    first_step, first_at = [], []
    for stream in streams_of(kind, count, loss, problem):
        live = LiveEstimator(problem, settings=settings)
        if clock == 'before':
            live.clock = BeforeClock(settings.gap_factor)
        elif confirm is not None:
            live.clock = StepClock(settings.period, settings.gap_factor, confirm=confirm)
        first: tuple[int, int] | None = None
        bad = 0
        received = 0
        for stamp, x, u in stream:
            done = []
            if x is not None:
                done += live.state(stamp, x)
            if u is not None:
                done += live.control(stamp, u)
            received += 1
            for item in done:
                out['pairs'] += 1
                est = item.estimate
                if not est.identified:
                    continue
                if first is None:
                    first = (item.pair.stamp // PERIOD_NS, received - 1)
                out['identified'] += 1
                out['certified'] += bool(est.certified)
                wrong = float(np.linalg.norm(est.weights - q) / np.linalg.norm(q)) > 1e-4
                out['wrong'] += wrong
                bad += wrong and bool(est.certified)
        out['pairs'] += len(live.flush())
        out['wrong_certified'] += bad
        out['wrong_certified_streams'] += bool(bad)
        if first is not None:
            first_step.append(first[0])
            first_at.append(first[1])
    out['first_step'] = statistics.median(first_step) if first_step else None
    out['first_at'] = statistics.median(first_at) if first_at else None
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--streams', type=int, default=200)
    parser.add_argument('--bags', type=int, default=1000)
    parser.add_argument('--confirm', type=int, help='StepClock confirm (default its own)')
    parser.add_argument('--clocks', default='given,learned,before')
    parser.add_argument('--json', metavar='OUT')
    args = parser.parse_args()
    problem = load_problem(config_path('sim1'))
    rows = [('report', args.bags, 0.0)] + [('per message', args.streams, p)
                                           for p in (0.0, 0.1, 0.3)]
    results = {}
    print('| data | loss | clock | streams | pairs | identified | certified | wrong '
          '| wrong and certified (streams) | first id: step (sample times in) |')
    print('|---|---:|---|---:|---:|---:|---:|---:|---:|---|')
    for kind, count, loss in rows:
        for clock in args.clocks.split(','):
            r = run(problem, kind, count, loss, clock, args.confirm)
            results[f'{kind}/{loss}/{clock}'] = r
            what = '10 % pairs + 3 % msgs' if kind == 'report' else f'{loss:.0%} per msg'
            print(f"| {kind} | {what} | {clock} | {r['streams']} | {r['pairs']} "
                  f"| {r['identified']} | {r['certified']} | {r['wrong']} "
                  f"| {r['wrong_certified']} ({r['wrong_certified_streams']}) "
                  f"| {r['first_step']} ({r['first_at']}) |", flush=True)
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as fh:
            json.dump(results, fh, indent=2)


if __name__ == '__main__':
    main()
