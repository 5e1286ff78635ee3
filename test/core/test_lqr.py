"""The one LQR gain (sioc_core.lqr): control.dlqr's numbers bit for bit, exact derivatives."""

from __future__ import annotations

import numpy as np
import pytest

from sioc_core.errors import ConfigError, NotApplicableError
from sioc_core.lqr import gain_derivatives, lqr_gain
from sioc_core.models import LinearModel, quadratic_weights
from sioc_core.paper import config_path
from sioc_core.problem import load_problem
from sioc_core.simulate import dlqr_gain, random_system
from sioc_ros.pipeline.demo_data import demo_gain


def _dlqr(model: LinearModel, q: np.ndarray) -> np.ndarray:
    import control

    Q, R = quadratic_weights(q, model.n, model.m, model.kind)
    return np.asarray(control.dlqr(model.A, model.B, Q, R)[0], dtype=float)


@pytest.mark.parametrize(('n', 'm', 'kind'), [(3, 1, 'diagonal'), (4, 2, 'diagonal'),
                                              (6, 3, 'diagonal'), (3, 2, 'full')])
def test_the_gain_is_control_dlqrs_bit_for_bit(n: int, m: int, kind: str) -> None:
    """simulate's data (and every figure measured on them) do not move."""
    for seed in range(40):
        base, q, _x0 = random_system(seed, n, m)
        model = LinearModel(base.A, base.B, kind)  # type: ignore[arg-type]
        if kind == 'full':  # positive definite Q and R from the diagonal draw
            rng = np.random.default_rng(seed)
            L = rng.normal(size=(n + m, n + m)) * 0.3 + np.diag(np.sqrt(q))
            W = L @ L.T
            q = np.concatenate([[W[i, j] * (1 if i == j else 2) for i in range(n)
                                 for j in range(i, n)],
                                [W[n + i, n + j] * (1 if i == j else 2) for i in range(m)
                                 for j in range(i, m)]])
        K, P = lqr_gain(model, q)
        assert np.array_equal(K, _dlqr(model, q)), seed
        assert np.array_equal(dlqr_gain(model, q), K)
        Q, _R = quadratic_weights(q, n, m, model.kind)
        residual = Q + model.A.T @ P @ (model.A - model.B @ K) - P  # the DARE
        assert np.max(np.abs(residual)) < 1e3 * np.finfo(float).eps * np.max(np.abs(P))


def test_the_paper_systems_gain_is_control_dlqrs() -> None:
    for name in ('sim1', 'sim2'):
        problem = load_problem(config_path(name))
        assert problem.linear is not None
        q = problem.demo().q_true
        assert np.array_equal(lqr_gain(problem.linear, q)[0], _dlqr(problem.linear, q))


def test_gain_derivatives_match_central_differences() -> None:
    model, q, _x0 = random_system(3, 4, 2)
    K, P = lqr_gain(model, q)
    dK = gain_derivatives(model, q, K, P)
    h = 1e-5
    for j in range(model.n_f):
        e = np.zeros(model.n_f)
        e[j] = h
        fd = (lqr_gain(model, q + e)[0] - lqr_gain(model, q - e)[0]) / (2 * h)
        # central differences: O(h²) truncation, rounding eps·|K|/h
        assert np.max(np.abs(dK[j] - fd)) < 1e-6 * max(1.0, float(np.max(np.abs(dK[j])))), j


def test_gain_derivatives_above_the_kronecker_size_use_lyapunov_solves() -> None:
    model, q, _x0 = random_system(5, 13, 2)
    K, P = lqr_gain(model, q)
    dK = gain_derivatives(model, q, K, P)
    h = 1e-5
    e = np.zeros(model.n_f)
    e[0] = h
    fd = (lqr_gain(model, q + e)[0] - lqr_gain(model, q - e)[0]) / (2 * h)
    assert np.max(np.abs(dK[0] - fd)) < 1e-6 * max(1.0, float(np.max(np.abs(dK[0]))))


def test_no_stabilising_solution_is_not_applicable_and_the_demo_names_its_key() -> None:
    model = LinearModel([[1.5, 0.0], [0.0, 0.5]], [[0.0], [1.0]])  # x1 unstable, unreachable
    with pytest.raises(NotApplicableError, match='Riccati'):
        lqr_gain(model, [1.0, 1.0, 1.0])
    with pytest.raises(ConfigError, match='demo.q_switch') as info:
        demo_gain(model, np.array([1.0, 1.0, 1.0]), 'demo.q_switch')
    assert info.value.key == 'demo.q_switch'
