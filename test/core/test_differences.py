"""Central differences and the Hamiltonian's Hessian: the one definition of each."""

from __future__ import annotations

import numpy as np

from sioc_core.differences import jacobian, partials, relative_steps
from sioc_core.examples import pendulum
from sioc_core.hamiltonian import (
    control_hessian,
    hessian,
    linear_control_hessian,
    linear_hessian,
    slopes,
)
from sioc_core.models import FunctionModel, LinearModel
from sioc_core.simulate import random_system

EPS = float(np.finfo(float).eps)


def test_jacobian_is_within_its_truncation_and_rounding_error() -> None:
    z = np.array([0.7, -2.5, 30.0])

    def fun(v: np.ndarray) -> np.ndarray:
        return np.array([np.sin(v[0]) * v[1], np.exp(v[1]) + v[2] ** 3])

    exact = np.array([[np.cos(z[0]) * z[1], np.sin(z[0]), 0.0],
                      [0.0, np.exp(z[1]), 3 * z[2] ** 2]])
    step = 1e-4
    h = relative_steps(z, step)
    assert np.array_equal(h, step * np.array([1.0, 2.5, 30.0]))
    J = jacobian(fun, z, step)
    assert J.shape == (2, 3) and J.flags.c_contiguous
    # |error| <= h²/6 · |f'''| + eps · |f| / h, per column (|f'''| <= 6 for x3³, ~|f| else)
    third = np.array([abs(z[1]) + 1.0, np.exp(z[1]) + 1.0, 6.0])
    bound = h ** 2 / 6 * third + 4 * EPS * np.max(np.abs(fun(z))) / h
    assert np.all(np.abs(J - exact) <= bound[None, :])


def test_partials_keep_the_shape_of_any_output() -> None:
    z = np.array([1.0, 2.0])
    d = partials(lambda v: np.outer(v, v), z, np.full(2, 1e-3))
    assert d.shape == (2, 2, 2)
    exact = np.stack([np.outer(e, z) + np.outer(z, e) for e in np.eye(2)])
    assert np.max(np.abs(d - exact)) < 1e-10  # quadratic: central differences are exact


def test_model_jacobians_by_differences_match_the_analytic_ones() -> None:
    analytic = pendulum()
    plain = FunctionModel(analytic.f, analytic.F, 2, 1)  # no Jacobians given
    x, u = np.array([0.4, -1.2]), np.array([0.8])
    for a, b in zip(analytic.jacobians(x, u), plain.jacobians(x, u), strict=True):
        assert np.max(np.abs(np.asarray(a) - b)) < 1e-7


def test_linear_hessian_is_the_differenced_one_for_a_linear_model() -> None:
    base, _q, _x0 = random_system(2, 3, 2)
    for kind in ('diagonal', 'full'):
        model = LinearModel(base.A, base.B, kind)  # type: ignore[arg-type]
        qq = np.linspace(0.5, 2.0, model.n_f)
        lam = np.array([0.3, -1.0, 2.0])
        x, u = np.array([1.0, -2.0, 0.5]), np.array([0.2, 3.0])
        H = hessian(slopes(model, x, u), qq, lam)
        exact = linear_hessian(model, qq)
        # the Jacobians are linear in z: only rounding, eps · |J| / h with h = fd_step
        assert np.max(np.abs(H - exact)) < 1e3 * EPS / model.fd_step * np.max(np.abs(exact))
        assert np.array_equal(H, H.T)
        assert np.array_equal(linear_control_hessian(model, qq), exact[3:, 3:])
        assert np.array_equal(control_hessian(slopes(model, x, u), qq, lam, 3), H[3:, 3:])


def test_pendulum_hessian_matches_second_differences_of_the_hamiltonian() -> None:
    model = pendulum()
    q, lam = np.array([2.0, 0.5, 1.0]), np.array([0.7, -1.3])
    x, u = np.array([0.4, -1.2]), np.array([0.8])
    H = hessian(slopes(model, x, u), q, lam)
    z = np.concatenate((x, u))

    def ham(v: np.ndarray) -> float:
        return float(q @ model.F(v[:2], v[2:]) + lam @ model.f(v[:2], v[2:]))

    h = 1e-3
    ref = np.empty((3, 3))
    for i, ei in enumerate(np.eye(3) * h):
        for j, ej in enumerate(np.eye(3) * h):
            ref[i, j] = (ham(z + ei + ej) - ham(z + ei - ej) - ham(z - ei + ej)
                         + ham(z - ei - ej)) / (4 * h * h)
    # O(h²) truncation (|H''''| ~ 1) and rounding eps·|H|/h²
    assert np.max(np.abs(H - ref)) < 1e-5
