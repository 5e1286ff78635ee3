"""``certified`` means one thing for every method: on noisy data, never certified and wrong.

Sim 1 and a random n = 4 system, observations with Gaussian noise of 1e-3 relative (per
signal, of its RMS), and no ``noise`` section in the problem (the estimator is not told):
no method may mark an estimate certified whose relative error exceeds 0.1, on a dozen
seeds each. The noisy-data estimator needs the noise model: it is told the true stds, ten
times too small ones (its residual test must then refuse) and ten times too large ones.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers_core import rel_err, sim_problem

from sioc_core.problem import Problem
from sioc_core.registry import METHODS
from sioc_core.simulate import dlqr_gain, simulate_lqr
from sioc_ros.pipeline.params import problem_from_params

SEEDS = range(12)
EPISODES, STEPS = 3, 40
NOISE = 1e-3


def random_n4() -> Problem:
    """A random stable n = 4, m = 2 system with diagonal weights (fixed seed)."""
    rng = np.random.default_rng(2024)
    A = rng.normal(size=(4, 4))
    A *= 0.95 / max(abs(np.linalg.eigvals(A)))
    B = rng.normal(size=(4, 2))
    q = np.exp(rng.uniform(np.log(0.1), np.log(10.0), 6))
    q /= q[-1]
    return problem_from_params({
        'system.n': 4, 'system.m': 2, 'system.A': A.ravel().tolist(),
        'system.B': B.ravel().tolist(), 'features.kind': 'diagonal',
        'normalization.index': 5, 'normalization.value': 1.0,
        'demo.q_true': q.tolist(), 'demo.x0': [1.0, -1.0, 0.5, 2.0]})


PROBLEMS = {'sim1': lambda: sim_problem('sim1'), 'random_n4': random_n4}


def noisy_episodes(problem: Problem, seed: int):
    """Episodes of closed-loop LQR data with 1e-3 relative noise on x and u."""
    model = problem.linear
    gain = dlqr_gain(model, problem.demo().q_true)
    rng = np.random.default_rng(seed)
    for _ in range(EPISODES):
        xs, us = simulate_lqr(model, gain, rng.normal(size=model.n) * 2.0, STEPS, problem.box)
        xs = xs + rng.normal(size=xs.shape) * NOISE * np.sqrt(np.mean(xs**2, axis=0))
        us = us + rng.normal(size=us.shape) * NOISE * np.sqrt(np.mean(us**2, axis=0))
        yield xs, us


@pytest.mark.parametrize('name', sorted(PROBLEMS))
@pytest.mark.parametrize('method', sorted(set(METHODS) - {'noisy'}))
def test_no_certified_wrong_estimate_on_noisy_data(name, method):
    problem = PROBLEMS[name]()
    assert problem.noise is None  # no noise section: the estimator is not told
    q = problem.demo().q_true
    wrong = []
    for seed, est, reason in identifications(problem, method):
        err = rel_err(est.weights, q)
        if est.certified and err > 0.1:
            wrong.append((seed, est.step, err, reason))
    assert not wrong, f'{len(wrong)} certified and wrong (seed, step, error, reason): {wrong[:5]}'


@pytest.mark.parametrize('name', sorted(PROBLEMS))
def test_the_noisy_data_do_mislead(name):
    """The test above has something to refuse: most of the batch method's estimates on
    these data are wrong (and none certified, with its reason), once it is told that the
    data are this imprecise (else every pair is off the dynamics: nothing is identified)."""
    problem = PROBLEMS[name]()
    q = problem.demo().q_true
    assert not list(identifications(problem, 'batch'))
    found = list(identifications(problem, 'batch', precision=0.1))
    wrong = [est for _, est, _ in found if rel_err(est.weights, q) > 0.1]
    assert len(wrong) > len(found) / 2 > 10
    assert {reason.split(':')[0] for _, est, reason in found} == {'numerics'}


def with_noise(problem: Problem, factor: float) -> tuple[Problem, np.ndarray, np.ndarray]:
    """The problem with a ``noise`` section of ``factor`` × the true absolute stds."""
    model = problem.linear
    xs, us = simulate_lqr(model, dlqr_gain(model, problem.demo().q_true),
                          np.full(model.n, 2.0), STEPS, problem.box)
    sx = NOISE * np.sqrt(np.mean(xs**2, axis=0))
    su = NOISE * np.sqrt(np.mean(us**2, axis=0))
    flat = {k: v.tolist() if isinstance(v, np.ndarray) else v
            for k, v in problem.params.items() if v is not None and k != 'estimator.method'}
    flat.update({'noise.state_std': (factor * sx).tolist(),
                 'noise.control_std': (factor * su).tolist()})
    return problem_from_params(flat), sx, su


@pytest.mark.parametrize('name', sorted(PROBLEMS))
@pytest.mark.parametrize('factor', [1.0, 0.1, 10.0])
def test_the_noisy_estimator_is_never_certified_and_wrong(name, factor):
    problem, sx, su = with_noise(PROBLEMS[name](), factor)
    assert problem.method == 'noisy'
    q = problem.demo().q_true
    model = problem.linear
    gain = dlqr_gain(model, q)
    certified, wrong = 0, []
    for seed in SEEDS:
        rng = np.random.default_rng(100 + seed)
        estimator = problem.estimator()
        for _ in range(EPISODES):
            xs, us = simulate_lqr(model, gain, rng.normal(size=model.n) * 2.0, STEPS,
                                  problem.box)
            xs = xs + rng.normal(size=xs.shape) * sx
            us = us + rng.normal(size=us.shape) * su
            estimator.break_sequence()
            for k, (x, u) in enumerate(zip(xs, us, strict=True)):
                est = estimator.update(x, u, step=k)
                if est.identified and est.certified:
                    certified += 1
                    if rel_err(est.weights, q) > 0.1:
                        wrong.append((seed, k, rel_err(est.weights, q)))
    assert not wrong, wrong[:5]
    if factor == 0.1:  # the noise is ten times what it was told: the residuals say so
        assert certified == 0


def identifications(problem: Problem, method: str, precision: float | None = None):
    """``(seed, estimate, certificate reason)`` of every identification over the seeds.

    ``precision``: the data's declared absolute precision (``estimator.data_precision``),
    without which an exact-data method finds every noisy pair off the dynamics.
    """
    for seed in SEEDS:
        estimator = problem.estimator(method)
        if precision is not None:
            estimator.set_precision(precision)
        for xs, us in noisy_episodes(problem, seed):
            estimator.break_sequence()
            for k, (x, u) in enumerate(zip(xs, us, strict=True)):
                est = estimator.update(x, u, step=k)
                if est.identified:
                    yield seed, est, estimator.certificate.reason
