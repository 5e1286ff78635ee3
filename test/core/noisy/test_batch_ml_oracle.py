"""Oracle test of the noisy-data estimator (issue 18): its final estimate is the batch ML.

``NoisyPMP`` claims to be the online form of the PMP-model maximum likelihood. The oracle
is :func:`sioc_core.crb.fit_pmp`, the same likelihood maximised over all the pairs at once
(variable projection, to ``xtol = 1e-12``), started from the online estimate and from the
truth, the lower cost kept. The tolerance is the issue's: every free weight within 0.1 of
the ML's own standard deviation (its Gauss–Newton bound at ``q̂``), i.e. the online
estimate's error adds at most 0.5 % to the ML's variance. Noise as the other noisy tests:
std σ × the per-coordinate std of the clean run (K + 1 states, K controls), the states'
noise drawn first.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers_core import sim_data

from sioc_core import crb
from sioc_core.constraints import Normalization
from sioc_core.noisy import NoisyPMP
from sioc_core.simulate import dlqr_gain, random_system, simulate_lqr

SIGMA = 1e-3
SEEDS = range(4)
TOLERANCE = 0.1  # in standard deviations of the ML


def sim1_case() -> tuple[object, Normalization, np.ndarray, np.ndarray, np.ndarray]:
    problem, xs, us = sim_data('sim1', None, 51)
    return (problem.model, problem.normalization, np.array([1.0, 4.0, 2.0, 3.0, 1.0]), xs,
            us[:50])


def random_case() -> tuple[object, Normalization, np.ndarray, np.ndarray, np.ndarray]:
    model, q, x0 = random_system(4)  # benchmarks/noise.py's random4
    xs, us = simulate_lqr(model, dlqr_gain(model, q), x0, 61)
    return model, Normalization(index=5), q, xs, us[:60]


def distance_to_ml(case: tuple[object, Normalization, np.ndarray, np.ndarray, np.ndarray],
                   seed: int) -> float:
    """Largest ``|q̂_i − q_ML,i| / std_ML,i`` over the free weights of one noisy run."""
    model, normalization, q, xs, us = case
    sx, su = crb.relative_noise(xs, us, SIGMA)
    rng = np.random.default_rng(seed)
    xn = (xs + rng.normal(size=xs.shape) * sx)[:us.shape[0]]
    un = us + rng.normal(size=us.shape) * su
    est = NoisyPMP(model, normalization, None, state_std=sx, control_std=su)
    rec = est.batch(xn, un)[-1]
    assert rec.identified
    assert rec.weights is not None
    fits = [crb.fit_pmp(model, xn, un, sx, su, normalization, start, None)
            for start in (rec.weights, q)]
    ml = min(fits, key=lambda f: f.cost)
    assert ml.success
    free = [i for i in range(q.shape[0]) if i != normalization.index]
    gap = np.abs(np.asarray(rec.weights) - ml.q)[free] / ml.bound.std[free]
    return float(gap.max())


@pytest.mark.parametrize('seed', SEEDS)
def test_final_estimate_is_the_batch_ml_on_noisy_sim1(seed: int) -> None:
    assert distance_to_ml(sim1_case(), seed) <= TOLERANCE


@pytest.mark.parametrize('seed', SEEDS)
def test_final_estimate_is_the_batch_ml_on_a_noisy_random_system(seed: int) -> None:
    assert distance_to_ml(random_case(), seed) <= TOLERANCE
