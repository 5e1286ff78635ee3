"""Lost messages never fool the step clock: lossy bags, estimated offline as the node would.

The case of the report: noise-free sim 1 episodes (12 of 30 steps, 50 Hz stamps, a
silent hole between episodes), 10 % of the pairs lost and 3 % of the single messages,
``input.period`` unset. No estimate may be certified and wrong; without loss the first
identification comes at the step it comes with the period given.
"""

from __future__ import annotations

import dataclasses
import io

import numpy as np
import pytest

from sioc_core.paper import config_path
from sioc_core.problem import Problem, load_problem
from sioc_core.simulate import dlqr_gain, simulate_lqr
from sioc_ros.pipeline import bag
from sioc_ros.pipeline.live import InputSettings, LiveEstimator

PERIOD_NS = 20_000_000  # 50 Hz
HOLE = 3  # silent sample times between episodes (as the demo publisher leaves)


@pytest.fixture(scope='module')
def sim1() -> Problem:
    return load_problem(config_path('sim1'))


def lossy_bag(path, problem: Problem, seed: int, episodes: int = 12, steps: int = 30,
              pair_loss: float = 0.10, message_loss: float = 0.03):
    """Write the report's bag; returns the true weights."""
    q = problem.demo().q_true
    gain = dlqr_gain(problem.linear, q)
    rng = np.random.default_rng(seed)
    k = 0
    with bag.BagWriter(path) as writer:
        writer.add_topic('/state', bag.JOINT_STATE)
        writer.add_topic('/control', bag.JOINT_STATE)
        for _ in range(episodes):
            xs, us = simulate_lqr(problem.linear, gain, rng.normal(size=problem.model.n),
                                  steps, problem.box)
            for x, u in zip(xs, us, strict=True):
                stamp = bag.DEFAULT_START_NS + k * PERIOD_NS
                k += 1
                if rng.random() < pair_loss:
                    continue
                if rng.random() >= message_loss:
                    writer.write('/state', stamp, bag.joint_state_cdr(
                        stamp, [f'x{i + 1}' for i in range(len(x))], position=x))
                if rng.random() >= message_loss:
                    writer.write('/control', stamp + 50_000, bag.joint_state_cdr(
                        stamp, [f'u{i + 1}' for i in range(len(u))], effort=u))
            k += HOLE
    return q


def certified_wrong(records, q, tol=1e-4):
    return [(r.step, float(np.linalg.norm(r.weights - q) / np.linalg.norm(q)))
            for r in records if r.identified and r.certified
            and np.linalg.norm(r.weights - q) > tol * np.linalg.norm(q)]


def test_lossy_bags_never_certify_a_wrong_estimate(sim1, tmp_path):
    """36 seeded bags of the report: 0 certified estimates with a relative error > 1e-4."""
    assert InputSettings.from_params(sim1.params).period is None  # the period is learned
    wrong, identified = {}, 0
    for seed in range(36):
        path = tmp_path / f'lossy{seed}.mcap'
        q = lossy_bag(path, sim1, seed)
        records = bag.estimate_bag(sim1, sim1.estimator(), path, stream=io.StringIO())
        identified += sum(r.identified and bool(r.certified) for r in records)
        if certified_wrong(records, q):
            wrong[seed] = certified_wrong(records, q)
    assert not wrong, f'certified and wrong (seed: [(step, error)]): {wrong}'
    assert identified >= 36 * 12  # and identifications keep coming, about one per episode


def test_first_identification_as_early_as_with_the_period_given(sim1):
    """No loss: the learned clock gives every pair the decision the given period gives."""
    q = sim1.demo().q_true
    gain = dlqr_gain(sim1.linear, q)
    rng = np.random.default_rng(5)
    settings = InputSettings.from_params(sim1.params)
    runs = {}
    for period in (None, PERIOD_NS * 1e-9):
        live = LiveEstimator(sim1, settings=dataclasses.replace(settings, period=period))
        out, k = [], 0
        rng = np.random.default_rng(5)
        for _ in range(3):
            xs, us = simulate_lqr(sim1.linear, gain, rng.normal(size=3), 30, sim1.box)
            for x, u in zip(xs, us, strict=True):
                live.state(k * PERIOD_NS, x)
                out += live.control(k * PERIOD_NS, u)
                k += 1
            k += HOLE
        out += live.flush()
        runs[period] = out
    learned, given = runs[None], runs[PERIOD_NS * 1e-9]
    assert [p.follows for p in learned] == [p.follows for p in given]
    assert [p.estimate.to_dict() for p in learned] == [p.estimate.to_dict() for p in given]
    first = next(i for i, p in enumerate(learned) if p.estimate.identified)
    assert first == 5  # sim 1: dims 8, 5, 4, 3, 2, 1 -> identified at the sixth pair
