"""Noise-robust SIOC: exact on clean data, graceful (finite, growing smoothly) under noise."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from helpers_core import rel_err, sim_data, sim_problem

from sioc_core import Estimate, Normalization
from sioc_core.errors import ConfigError
from sioc_core.models import LinearModel
from sioc_core.problem import problem_from_params
from sioc_core.robust import RobustSIOC
from sioc_core.simulate import dlqr_gain, simulate_lqr

Q1 = np.array([1.0, 4.0, 2.0, 3.0, 1.0])
SIGMAS = (0.0, 1e-4, 1e-3, 1e-2)


def random_system(n: int, m: int, seed: int) -> tuple[LinearModel, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    A *= rng.uniform(0.6, 0.95) / np.max(np.abs(np.linalg.eigvals(A)))
    q = rng.uniform(0.5, 5.0, n + m)
    q[-1] = 1.0
    return LinearModel(A, rng.normal(size=(n, m))), q, rng.normal(size=n)


def noisy(xs: np.ndarray, us: np.ndarray, sigma: float,
          seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Noise of std σ·rms(x) on states and σ·rms(u) on controls (as benchmarks/compare.py)."""
    rng = np.random.default_rng(seed)
    return (xs + sigma * np.sqrt(np.mean(xs ** 2)) * rng.normal(size=xs.shape),
            us + sigma * np.sqrt(np.mean(us ** 2)) * rng.normal(size=us.shape))


def check_finite(records: list[Estimate]) -> None:
    for r in records:
        assert r.weights is None or np.all(np.isfinite(r.weights))
        stats = r.stats or {}
        assert not math.isnan(stats.get('sigma_ratio', 0.0))
        assert math.isfinite(stats.get('rel_residual', 0.0))


@pytest.mark.parametrize('x0', [None, [0.3, -1.2, 0.8]])
def test_noise_free_sim1_matches_sioc(x0: list[float] | None) -> None:
    problem, xs, us = sim_data('sim1', x0=x0)
    recs = problem.estimator('robust').batch(xs, us)
    ids = [r for r in recs if r.identified]
    assert ids[0].step == 5  # as SIOC: dims 5, 4, 3, 2, 1
    assert [r.dim for r in recs[:6]] == [6, 5, 4, 3, 2, 1]
    assert recs[0].action == 'reinit' and all(r.action == 'intersect' for r in recs[1:])
    assert max(rel_err(r.weights, Q1) for r in ids) < 1e-8
    # one certificate rule for every method: robust supplies no error bound
    assert not any(r.certified for r in ids)
    assert max(r.steps_in_cycle for r in recs) == 20  # β = 1 - 1/20


def test_sim2_constraints_drop_the_rows() -> None:
    problem, xs, us = sim_data('sim2')
    recs = problem.estimator('robust').batch(xs, us)
    for r, u in zip(recs, us, strict=True):
        if not problem.box.interior(u):
            assert r.action == 'skip' and r.dim is None and not r.identified
    last_active = max(i for i, u in enumerate(us) if not problem.box.interior(u))
    assert recs[last_active + 1].action == 'reinit'
    ids = [r for r in recs if r.identified]
    assert any(r.step > last_active for r in ids)
    assert max(rel_err(r.weights, Q1) for r in ids) < 1e-6


def test_error_grows_smoothly_with_noise_and_never_nan() -> None:
    """Median error over 4 random systems rises with σ; every record stays finite."""
    medians = []
    for i, sigma in enumerate(SIGMAS):
        errors = []
        for seed in range(4):
            model, q, x0 = random_system(4, 2, 77 + seed)
            xs, us = simulate_lqr(model, dlqr_gain(model, q), x0, 60)
            xn, un = noisy(xs, us, sigma, 10 * seed + i)
            recs = RobustSIOC(model, Normalization(index=5)).batch(xn, un)
            check_finite(recs)
            errors += [rel_err(r.weights, q) for r in recs if r.identified]
        assert errors, sigma
        medians.append(float(np.median(errors)))
    assert medians[0] < 1e-9
    assert medians[1] < 0.05
    assert all(a < b for a, b in itertools.pairwise(medians)), medians
    assert medians[-1] < 1.0


@pytest.mark.parametrize('sigma', SIGMAS)
def test_sim1_noise_no_exception_no_nan(sigma: float) -> None:
    problem, xs, us = sim_data('sim1', steps=80)
    xn, un = noisy(xs, us, sigma, 3)
    for solver in ('ls', 'svd'):
        est = RobustSIOC(problem.model, problem.normalization, forgetting=0.9, solver=solver)
        recs = est.batch(xn, un)
        check_finite(recs)
        assert all(r.dim is None or 0 <= r.dim <= est.N for r in recs)
    # the exact estimator stops identifying under noise; the robust one keeps going
    exact = problem.estimator('rows').batch(xn, un)
    if sigma >= 1e-3:
        assert not any(r.identified for r in exact)
        assert any(r.identified for r in recs)


def test_degenerate_and_wild_inputs() -> None:
    problem = sim_problem('sim1')
    est = problem.estimator('robust')
    rng = np.random.default_rng(0)
    recs = [est.update(np.zeros(3), np.zeros(2)) for _ in range(5)]  # no information
    recs += [est.update(rng.normal(size=3) * 1e6, rng.normal(size=2) * 1e-6)
             for _ in range(30)]
    recs += [est.update(rng.normal(size=3), rng.normal(size=2)) for _ in range(30)]
    check_finite(recs)
    est1 = RobustSIOC(problem.model, problem.normalization, forgetting=1.0)
    check_finite(est1.batch(rng.normal(size=(200, 3)) * 1e3, rng.normal(size=(200, 2))))
    with pytest.raises(ValueError, match='NaN'):
        est.update([np.inf, 0.0, 0.0], [0.0, 0.0])


def test_known_norm_and_interface() -> None:
    problem, xs, us = sim_data('sim1')
    norm = Normalization(norm=float(np.linalg.norm(Q1)))
    est = RobustSIOC(problem.model, norm)
    ids = [r for r in est.batch(xs, us) if r.identified]
    assert ids and max(rel_err(r.weights, Q1) for r in ids) < 1e-8
    assert est.R.shape[0] <= est.N and est.window == pytest.approx(20.0)
    est.break_sequence()
    assert est.update(xs[0], us[0]).action == 'reinit'
    est.reset()
    assert est.q is None and est.k == 0
    with pytest.raises(ValueError, match='forgetting'):
        RobustSIOC(problem.model, norm, forgetting=0.0)
    with pytest.raises(ValueError, match='solver'):
        RobustSIOC(problem.model, norm, solver='qr')


def test_problem_keys_forgetting_and_window() -> None:
    p = sim_problem('sim1').params
    base = {k: p[k] for k in ('system.n', 'system.m')}
    base |= {'system.A': p['system.A'].tolist(), 'system.B': p['system.B'].tolist(),
             'normalization.index': 4}
    est = problem_from_params({**base, 'estimator.method': 'robust',
                               'estimator.window': 50}).estimator()
    assert isinstance(est, RobustSIOC) and est.forgetting == pytest.approx(0.98)
    est = problem_from_params({**base, 'estimator.forgetting': 0.8,
                               'estimator.robust_gap_min': 5.0}).estimator('robust')
    assert est.forgetting == 0.8 and est.gap_min == 5.0
    with pytest.raises(ConfigError, match='estimator.forgetting'):
        problem_from_params({**base, 'estimator.forgetting': 1.5})
