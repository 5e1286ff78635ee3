"""Message loss: how many identifications, how many wrong, with the period given or learned.

Usage::

    .venv/bin/python benchmarks/loss.py [--streams 200] [--json OUT]

The node's message handling (:class:`sioc_ros.pipeline.live.LiveEstimator`, ROS-free) on sim 1
streams of 4 episodes × 50 steps (random x0, a 3-step hole between episodes), each
state and each control lost independently with probability ``p``. A lost pair is a
missing step; the estimator must break its cycle there. With ``input.period`` given
the step clock knows the sample time; learned, it trusts the first stamp difference,
and a hole among the first pairs of a stream is then taken for the period.
"""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np

from sioc_core.paper import config_path
from sioc_core.problem import load_problem
from sioc_core.simulate import dlqr_gain, simulate_lqr
from sioc_ros.pipeline.live import InputSettings, LiveEstimator

PERIOD_NS = 20_000_000


def run(streams: int, loss: float, period: float | None) -> dict[str, int]:
    problem = load_problem(config_path('sim1'))
    model = problem.linear
    assert model is not None
    q = problem.demo().q_true
    gain = dlqr_gain(model, q)
    settings = dataclasses.replace(InputSettings.from_params(problem.params), period=period)
    out = {'pairs': 0, 'identified': 0, 'wrong': 0, 'wrong_certified': 0}
    for seed in range(streams):
        rng = np.random.default_rng(seed)
        live = LiveEstimator(problem, settings=settings)
        step = 0
        for _ in range(4):
            xs, us = simulate_lqr(model, gain, rng.normal(size=model.n), 50)
            for x, u in zip(xs, us, strict=True):
                stamp = step * PERIOD_NS
                done = []
                if rng.random() >= loss:
                    done += live.state(stamp, x)
                if rng.random() >= loss:
                    done += live.control(stamp, u)
                for item in done:
                    out['pairs'] += 1
                    est = item.estimate
                    if est.identified:
                        out['identified'] += 1
                        wrong = float(np.linalg.norm(est.weights - q) / np.linalg.norm(q)) > 1e-6
                        out['wrong'] += wrong
                        out['wrong_certified'] += wrong and bool(est.certified)
                step += 1
            step += 3
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--streams', type=int, default=200)
    parser.add_argument('--json', metavar='OUT')
    args = parser.parse_args()
    results = {}
    print('| loss per message | input.period | pairs | identified | wrong (> 1e-6) '
          '| wrong and certified |')
    print('|---:|---|---:|---:|---:|---:|')
    for loss in (0.0, 0.1, 0.3):
        for period in (0.02, None):
            r = run(args.streams, loss, period)
            results[f'{loss}/{period}'] = r
            print(f"| {loss:.0%} | {'given' if period else 'learned'} | {r['pairs']} "
                  f"| {r['identified']} | {r['wrong']} | {r['wrong_certified']} |", flush=True)
    print(f'{args.streams} streams of 200 sim 1 steps per row')
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as fh:
            json.dump(results, fh, indent=2)


if __name__ == '__main__':
    main()
