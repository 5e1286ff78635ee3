"""Models: features and Jacobians, user models, and a nonlinear system end to end."""

from __future__ import annotations

import numpy as np
import pytest
from helpers_core import rel_err

from sioc_core import SIOC, LinearModel, ModelError, Normalization, load_model
from sioc_core.examples import pendulum
from sioc_core.models import FunctionModel, feature_labels, quadratic_weights
from sioc_core.problem import problem_from_params
from sioc_core.simulate import optimal_trajectory

RNG = np.random.default_rng(0)


@pytest.mark.parametrize('kind', ['diagonal', 'full'])
def test_linear_features_and_jacobians_match_finite_differences(kind: str) -> None:
    A, B = RNG.normal(size=(3, 3)), RNG.normal(size=(3, 2))
    model = LinearModel(A, B, kind)  # type: ignore[arg-type]
    x, u = RNG.normal(size=3), RNG.normal(size=2)
    q = RNG.uniform(0.5, 2.0, model.n_f)
    Q, R = quadratic_weights(q, 3, 2, kind)  # type: ignore[arg-type]
    assert np.isclose(q @ model.F(x, u), 0.5 * (x @ Q @ x + u @ R @ u))
    reference = FunctionModel(model.f, model.F, 3, 2)  # central differences only
    for got, want in zip(model.jacobians(x, u), reference.jacobians(x, u), strict=True):
        np.testing.assert_allclose(got, want, atol=1e-7)
    Mt, S = model.stage_rows(x, u)
    fx, fu, Fx, Fu = model.jacobians(x, u)
    np.testing.assert_array_equal(Mt, np.hstack((fx.T, Fx.T)))
    np.testing.assert_array_equal(S, np.hstack((fu.T, Fu.T)))


def test_full_feature_order() -> None:
    assert feature_labels(2, 2, 'full') == ['x1^2', 'x1*x2', 'x2^2', 'u1^2', 'u1*u2', 'u2^2']
    assert feature_labels(3, 2, 'diagonal') == ['x1^2', 'x2^2', 'x3^2', 'u1^2', 'u2^2']
    model = LinearModel(np.eye(2), np.eye(2), 'full')
    np.testing.assert_allclose(model.F(np.array([1.0, 2.0]), np.array([3.0, 4.0])),
                               0.5 * np.array([1, 2, 4, 9, 12, 16]))


def test_bad_linear_shapes() -> None:
    with pytest.raises(ModelError, match=r'expected \(2, 2\)'):
        LinearModel(np.eye(3), np.ones((2, 1)))
    with pytest.raises(ModelError, match='feature kind'):
        LinearModel(np.eye(2), np.ones((2, 1)), 'cubic')  # type: ignore[arg-type]


def test_load_model_errors() -> None:
    with pytest.raises(ModelError, match='package.module:factory'):
        load_model('no_colon')
    with pytest.raises(ModelError, match='cannot import'):
        load_model('no_such_module_xyz:factory')
    with pytest.raises(ModelError, match='no callable'):
        load_model('sioc_core.examples:nothing')
    with pytest.raises(ModelError, match='factory raised ValueError'):
        load_model('sioc_core.examples:pendulum', {'features': 'cubic'})


@pytest.mark.parametrize('analytic,bound', [(True, 1e-8), (False, 1e-5)])
def test_nonlinear_pendulum_end_to_end(analytic: bool, bound: float) -> None:
    q = np.array([2.0, 0.5, 1.0])
    xs, us = optimal_trajectory(pendulum(), q, np.array([1.5, 0.0]), 40)
    params = {'system.model': 'sioc_core.examples:pendulum',
              'system.params.analytic': analytic, 'normalization.index': 2}
    problem = problem_from_params(params, allow_code=True)
    records = problem.estimator().batch(xs, us)
    # N - 1 = 4 rows after two steps: dimension 1, then one more pair for a spare row
    # (the certificate's redundancy check) before the identification
    assert [r.dim for r in records][:7] == [None, 3, 2, 1, 1, 2, 1]
    assert 'waiting for spare rows' in records[3].reason
    ids = [r for r in records if r.identified]
    assert len(ids) >= 12
    assert max(rel_err(r.weights, q) for r in ids) <= bound


def test_nonlinear_full_features_identify_when_identifiable() -> None:
    # the input moves the angle too (beta): no quadratic telescoping term hides in F
    q = np.array([2.0, 0.6, 0.5, 1.0])
    model = pendulum(features='full', beta=0.5)
    xs, us = optimal_trajectory(model, q, np.array([1.5, 0.0]), 40)
    records = SIOC(model, Normalization(index=3)).batch(xs, us)
    ids = [r for r in records if r.identified]
    assert len(ids) >= 8
    assert max(rel_err(r.weights, q) for r in ids) <= 1e-8


def test_nonlinear_full_features_honest_when_not_identifiable() -> None:
    # plain pendulum: q and q + p·[0, 2dt, dt², 0] explain the same motion
    q = np.array([2.0, 0.6, 0.5, 1.0])
    model = pendulum(features='full')
    xs, us = optimal_trajectory(model, q, np.array([1.5, 0.0]), 40)
    records = SIOC(model, Normalization(index=3)).batch(xs, us)
    assert [r.dim for r in records][-10:] == [2] * 10
    assert not any(r.identified for r in records)
