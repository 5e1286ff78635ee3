"""The certificate's jump guard (issue 18): an unexplained jump of the estimate is not certified.

:class:`~sioc_core.noisy.guard.JumpGuard` withdraws ``certified`` (never the estimate)
when the published estimate moves by more than the ``1 − alpha`` quantile of ``χ²_p`` in
the previous estimate's own covariance without a detected change, until it agrees again
with the estimate before the jump. Data: the random 4-state system (benchmarks/noise.py's
random4), four LQR episodes of 60 pairs from random starts, noise σ = 1e-3 × the
per-coordinate std of the clean pairs, ``noise.scale: estimate``; a burst of six control
outliers of ±30 σ at pairs 150-155 (a heavy-tailed burst the scale estimate absorbs: no
change alarm).
"""

from __future__ import annotations

import numpy as np
from helpers_core import lqr_episodes
from scipy.stats import chi2

from sioc_core import crb
from sioc_core.certificate import Verdict
from sioc_core.constraints import Normalization
from sioc_core.noisy import NoisyPMP
from sioc_core.noisy.guard import JumpGuard
from sioc_core.simulate import dlqr_gain, random_system

EPISODES, LENGTH, SIGMA = 4, 60, 1e-3
BURST = slice(150, 156)
ALPHA = 1e-4  # Tuning.alpha
JUMPED = 'the estimate jumped'


def burst_stream() -> tuple[NoisyPMP, list, np.ndarray]:
    model, q, x0 = random_system(4)
    rng = np.random.default_rng(0)
    X, U = lqr_episodes(model, dlqr_gain(model, q), rng, EPISODES, LENGTH,
                        float(np.linalg.norm(x0)))
    sx, su = crb.relative_noise(X, U, SIGMA)
    xn = X + rng.normal(size=X.shape) * sx
    un = U + rng.normal(size=U.shape) * su
    un[BURST] += 30.0 * su * np.sign(rng.normal(size=un[BURST].shape))
    est = NoisyPMP(model, Normalization(index=5), state_std=sx, control_std=su,
                   scale='estimate')
    recs = []
    for k in range(X.shape[0]):
        if k and k % LENGTH == 0:
            est.break_sequence()
        rec = est.update(xn[k], un[k], step=k + k // LENGTH)
        recs.append((rec, est.certificate.reason if rec.identified else rec.reason))
    return est, recs, q / q[5]


def test_a_burst_that_moves_the_estimate_without_an_alarm_withdraws_the_certificate() -> None:
    _, recs, q = burst_stream()
    assert not any(rec.change is not None for rec, _ in recs)  # no alarm: the guard's case
    assert any(rec.certified for rec, _ in recs[:BURST.start])  # certified before the burst
    jumped = [k for k, (_, why) in enumerate(recs) if why.startswith(JUMPED)]
    assert jumped and jumped[0] > BURST.start
    for k in jumped:
        assert not recs[k][0].certified
    # every certified record is within the certificate's claim (4 rms stds ≤ 0.1)
    for rec, _ in recs:
        if rec.certified:
            err = np.linalg.norm(np.asarray(rec.weights) - q) / np.linalg.norm(q)
            assert err <= 0.1


def test_nested_means_never_jump_and_a_shift_is_held_until_it_returns() -> None:
    """Running means of Gaussian draws (a nested least squares): ``d²`` stays below the limit."""
    p, sigma = 3, 0.5
    rng = np.random.default_rng(1)
    guard = JumpGuard(p, ALPHA)
    ok = Verdict(True, 'certified')
    draws = rng.normal(size=(2000, p)) * sigma
    means = np.cumsum(draws, axis=0) / np.arange(1, 2001)[:, None]
    for k in range(10, 2000):
        C = np.eye(p) * sigma ** 2 / (k + 1)
        assert guard.check(ok, means[k], C, armed=True).certified
    q0, C = means[-1], np.eye(p) * sigma ** 2 / 2000
    std = sigma / np.sqrt(2000)
    limit = chi2.isf(ALPHA, p)
    shift = np.array([np.sqrt(limit) * 1.5 * std, 0.0, 0.0])  # 1.5 × the limit's radius
    held = guard.check(ok, q0 + shift, C, armed=True)
    assert not held.certified
    assert held.reason.startswith(JUMPED)
    assert not guard.check(ok, q0 + shift, C, armed=True).certified  # stays withdrawn
    assert guard.check(ok, q0, C, armed=True).certified  # back at the reference
    # unarmed (before settling) a move is not a jump
    fresh = JumpGuard(p, ALPHA)
    fresh.check(ok, q0, C, armed=False)
    assert fresh.check(ok, q0 + shift, C, armed=False).certified
