"""A noise misdeclared by a common factor (issue 18): said so, no change alarm, its std.

The likelihood of the PMP model is the same up to a constant factor when every declared
std is a third of the true one, so its maximum is the same ``q``: ``noisy`` must not
take the residuals for a change of the weights, must say the noise is misdeclared (and
by about how much) and the std it publishes must be the noise found's.
Data: sim 1, five LQR episodes of 40 pairs from random starts (gaps between them), noise
σ = 1e-3 × the per-coordinate std of the clean pairs, states' noise drawn first.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers_core import lqr_episodes, sim_problem
from scipy.stats import chi2

from sioc_core import crb
from sioc_core.noisy import NoisyPMP
from sioc_core.simulate import dlqr_gain

Q_SIM = np.array([1.0, 4.0, 2.0, 3.0, 1.0])
FACTOR = 3.0  # true noise / declared noise
SIGMA = 1e-3
EPISODES, LENGTH = 5, 40


def episodes(seed: int) -> tuple[object, object, np.ndarray, np.ndarray, np.ndarray,
                                  np.ndarray]:
    problem = sim_problem('sim1')
    model = problem.model
    gain = dlqr_gain(model, Q_SIM)
    rng = np.random.default_rng(seed)
    X, U = lqr_episodes(model, gain, rng, EPISODES, LENGTH, 2.0)
    sx, su = crb.relative_noise(X, U, SIGMA)
    xn = X + rng.normal(size=X.shape) * sx
    un = U + rng.normal(size=U.shape) * su
    return model, problem.normalization, xn, un, sx, su


def run(model: object, normalization: object, xn: np.ndarray, un: np.ndarray,
        sx: np.ndarray, su: np.ndarray) -> tuple[NoisyPMP, list]:
    est = NoisyPMP(model, normalization, state_std=sx, control_std=su)
    recs = []
    for k in range(xn.shape[0]):
        if k and k % LENGTH == 0:
            est.break_sequence()
        recs.append(est.update(xn[k], un[k], step=k + k // LENGTH))
    return est, recs


@pytest.mark.parametrize('seed', range(3))
def test_a_misdeclared_noise_is_named_not_taken_for_a_change(seed: int) -> None:
    model, norm, xn, un, sx, su = episodes(seed)
    told, recs = run(model, norm, xn, un, sx / FACTOR, su / FACTOR)
    assert all(r.change is None for r in recs)  # no alarm
    last = recs[-1]
    assert last.identified and not last.certified
    assert told.certificate.reason.startswith('noise misdeclared')
    # the factor: from χ² sums of >= 100 dof (relative sd <= 1/sqrt(200) = 7 %) or the
    # median of 20 dynamics offsets (relative sd about 12 % on n = 3): within 4 sd
    found = float(told.certificate.reason.split('residuals ')[1].split(' times')[0])
    assert abs(found / FACTOR - 1.0) <= 4 * 0.12
    # the published covariance is the noise found's: the estimate is consistent with it
    # (Mahalanobis d² below the 1 - 1e-3 quantile of χ² on the free weights: fails once in
    # a thousand runs when it is right)
    free = [i for i in range(Q_SIM.shape[0]) if i != norm.index]
    d = (np.asarray(last.weights) - Q_SIM)[free]
    C = np.asarray(last.covariance)[np.ix_(free, free)]
    assert float(d @ np.linalg.solve(C, d)) <= chi2.ppf(1 - 1e-3, len(free))
