"""Output-error ML (LQR model): exact on clean data, at the floor and calibrated under noise."""

from __future__ import annotations

import numpy as np
import pytest
from helpers_core import rel_err, sim_problem

from sioc_core import crb
from sioc_core.constraints import Normalization
from sioc_core.errors import NotApplicableError
from sioc_core.examples import pendulum
from sioc_core.models import LinearModel
from sioc_core.output_error import fit_output_error
from sioc_core.simulate import dlqr_gain, simulate_lqr

Q1 = np.array([1.0, 4.0, 2.0, 3.0, 1.0])


def clean(name: str, x0: np.ndarray | None = None,
          steps: int = 50) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    problem = sim_problem(name)
    assert problem.linear is not None
    start = problem.demo().x0 if x0 is None else x0
    xs, us = simulate_lqr(problem.linear, dlqr_gain(problem.linear, Q1), start, steps + 1,
                          problem.box)
    return xs, xs[:steps], us[:steps]


def test_noise_free_exact_and_every_start_agrees() -> None:
    problem = sim_problem('sim1')
    _all, xs, us = clean('sim1', np.array([-2.0, 0.5, 1.5]))
    fit = fit_output_error(problem.model, xs, us, 1e-6, 1e-6, problem.normalization)
    assert rel_err(fit.q, Q1) < 1e-7 and fit.success
    assert np.allclose(fit.x0[0], xs[0], atol=1e-9)
    assert len(fit.starts) == 5  # flat + 4 random
    assert all(cost < 1e-6 for _start, cost in fit.starts)
    assert fit.std[4] == 0.0


def test_singular_dynamics_with_the_box_active() -> None:
    problem = sim_problem('sim2')
    _all, xs, us = clean('sim2')
    assert np.any(np.isclose(us, -0.2))
    fit = fit_output_error(problem.model, xs, us, 1e-6, 1e-6, problem.normalization,
                           problem.box, n_random=1)
    assert rel_err(fit.q, Q1) < 1e-6


def test_missing_step_starts_a_new_run() -> None:
    problem = sim_problem('sim1')
    _all, xs, us = clean('sim1', steps=60)
    steps = np.r_[np.arange(30), np.arange(40, 60)]  # steps 30..39 missing
    fit = fit_output_error(problem.model, xs[steps], us[steps], 1e-6, 1e-6,
                           problem.normalization, steps=steps, n_random=0)
    assert fit.x0.shape == (2, 3)
    assert np.allclose(fit.x0[1], xs[40], atol=1e-8)
    assert rel_err(fit.q, Q1) < 1e-7


def test_known_norm() -> None:
    problem = sim_problem('sim1')
    _all, xs, us = clean('sim1')
    norm = Normalization(norm=2.0)
    fit = fit_output_error(problem.model, xs, us, 1e-6, 1e-6, norm, n_random=1)
    assert rel_err(fit.q, Q1 * 2.0 / np.linalg.norm(Q1)) < 1e-7
    assert abs(fit.q @ fit.covariance @ fit.q) < 1e-9 * np.trace(fit.covariance)


def test_user_model_refused() -> None:
    with pytest.raises(NotApplicableError, match='linear system'):
        fit_output_error(pendulum(), np.zeros((5, 2)), np.zeros((5, 1)), 1.0, 1.0,
                         Normalization(index=2))


def test_sim1_noisy_accuracy_and_calibrated_intervals() -> None:
    # noise.md's set-up: σ = 1e-3 × the per-coordinate std of the clean run (51 states),
    # rng = default_rng(seed) drawing the x noise (51×3) first, then the u noise (50×2)
    problem = sim_problem('sim1')
    xs_all, _xs, us = clean('sim1', np.array([1.0, 1.0, 1.0]))
    sx, su = crb.relative_noise(xs_all, us, 1e-3)
    errors, covered, scales = [], [], []
    for seed in range(24):
        rng = np.random.default_rng(seed)
        xn = xs_all + rng.normal(size=xs_all.shape) * sx
        un = us + rng.normal(size=us.shape) * su
        fit = fit_output_error(problem.model, xn[:50], un, sx, su, problem.normalization,
                               n_random=1)
        errors.append(rel_err(fit.q, Q1))
        covered += list(np.abs(fit.q - Q1)[:4] <= 1.96 * fit.std[:4])
        scales.append(fit.scale)
    median, p90 = np.median(errors), np.percentile(errors, 90)
    # noise.md: 0.028 / 0.072 (24 seeds; ±30 % scatter); LQR floor rms 0.055
    assert 0.7 * 0.028 <= median <= 1.3 * 0.028
    assert 0.7 * 0.072 <= p90 <= 1.3 * 0.072
    assert 0.90 <= np.mean(covered) <= 0.98
    assert 0.9 < np.median(scales) < 1.1  # the residuals are as large as the stated noise


def test_random_system_reaches_the_lqr_floor() -> None:
    rng = np.random.default_rng(11)
    A = rng.normal(size=(4, 4))
    A *= 0.85 / np.max(np.abs(np.linalg.eigvals(A)))
    model = LinearModel(A, rng.normal(size=(4, 2)))
    q = np.array([2.0, 0.7, 3.1, 1.4, 2.2, 1.0])
    norm = Normalization(index=5)
    x0 = 2.0 * rng.normal(size=4)
    xs, us = simulate_lqr(model, dlqr_gain(model, q), x0, 61)
    sx, su = crb.relative_noise(xs, us[:60], 1e-3)
    bound = crb.crb_lqr(model, q, x0, 60, sx, su, norm)
    errs = []
    for seed in range(16):
        r = np.random.default_rng(100 + seed)
        xn = xs + r.normal(size=xs.shape) * sx
        un = us[:60] + r.normal(size=(60, 2)) * su
        fit = fit_output_error(model, xn[:60], un, sx, su, norm, n_random=1)
        errs.append(rel_err(fit.q, q))
    # the efficient median of |e|/|q|, within the 16-seed scatter
    efficient = bound.efficient_error((0.5,))[0]
    assert 0.6 * efficient <= np.median(errs) <= 1.5 * efficient
