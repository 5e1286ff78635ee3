"""The square-root information kernel of noisy (sioc_core.noisy.srif) against numpy lstsq.

Every operation is checked on random stacked rows ``‖A z − y‖²``: the factor ``[R | b]``
after :func:`absorb` must give lstsq's solution, residual (the innovation), covariance
``(AᵀA)⁻¹`` and marginal (Schur complement). Tolerances: a small multiple of
``eps · cond(A)`` (the problems here have ``cond(A)`` below 1e3).
"""

from __future__ import annotations

import numpy as np
import pytest

from sioc_core.noisy import srif

EPS = np.finfo(float).eps


def problem(seed: int, rows: int, cols: int) -> tuple[np.ndarray, np.ndarray, float]:
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(rows, cols))
    y = rng.normal(size=rows)
    return A, y, float(np.linalg.cond(A))


def factor(A: np.ndarray, y: np.ndarray, k: int) -> srif.Absorbed:
    c = A.shape[1] - k
    rows = np.asfortranarray(np.column_stack((A, y)))
    return srif.absorb(rows, k, np.triu(np.ones((c, c + 1))))


@pytest.mark.parametrize('seed', range(5))
@pytest.mark.parametrize(('k', 'c'), [(0, 4), (3, 5), (2, 1)])
def test_absorb_solve_and_innovation_match_lstsq(seed: int, k: int, c: int) -> None:
    A, y, cond = problem(seed, 3 * (k + c), k + c)
    z_ls, res, _, _ = np.linalg.lstsq(A, y, rcond=None)
    out = factor(A, y, k)
    assert out.dof == A.shape[0] - (k + c)
    assert out.e2 == pytest.approx(float(res[0]), rel=100 * EPS * cond)
    z = srif.solve(out.Rb[:, :-1], out.Rb[:, -1])
    assert z is not None
    tol = 100 * EPS * cond * np.linalg.norm(z_ls)
    assert np.linalg.norm(z - z_ls[k:]) <= tol
    eliminated = srif.back_substitute(out.elim, k, z)  # the eliminated unknowns given z
    assert np.linalg.norm(eliminated - z_ls[:k]) <= tol


@pytest.mark.parametrize('seed', range(5))
def test_absorb_in_two_steps_equals_one_batch(seed: int) -> None:
    """Rows absorbed into an existing factor: the same as all rows at once."""
    A, y, cond = problem(seed, 20, 5)
    first = factor(A[:8], y[:8], 0)
    stacked = np.vstack((first.Rb, np.column_stack((A[8:], y[8:]))))
    second = srif.absorb(np.asfortranarray(stacked), 0, np.triu(np.ones((5, 6))))
    z = srif.solve(second.Rb[:, :-1], second.Rb[:, -1])
    z_ls, res = np.linalg.lstsq(A, y, rcond=None)[:2]
    assert z is not None
    assert np.linalg.norm(z - z_ls) <= 100 * EPS * cond * np.linalg.norm(z_ls)
    assert first.e2 + second.e2 == pytest.approx(float(res[0]), rel=100 * EPS * cond)


@pytest.mark.parametrize('seed', range(5))
def test_covariance_is_the_inverse_information(seed: int) -> None:
    A, y, cond = problem(seed, 15, 6)
    out = factor(A, y, 0)
    R = out.Rb[:, :-1]
    full = np.linalg.inv(A.T @ A)
    for lo in (0, 2, 5):
        C = srif.covariance(R, lo)
        assert C is not None
        assert np.allclose(C, full[lo:, lo:], rtol=0, atol=100 * EPS * cond**2 * np.abs(full).max())


@pytest.mark.parametrize('seed', range(5))
def test_marginalise_is_the_schur_complement(seed: int) -> None:
    A, y, cond = problem(seed, 15, 6)
    Rb = factor(A, y, 0).Rb
    lo, hi = 2, 4
    out = srif.marginalise(Rb, lo, hi)
    assert np.all(out[:, lo:hi] == 0.0)
    keep = [0, 1, 4, 5]
    info = A.T @ A
    schur = (info[np.ix_(keep, keep)] - info[np.ix_(keep, [2, 3])]
             @ np.linalg.solve(info[np.ix_([2, 3], [2, 3])], info[np.ix_([2, 3], keep)]))
    Rk = out[:, keep]
    scale = np.abs(info).max()
    assert np.allclose(Rk.T @ Rk, schur, rtol=0, atol=100 * EPS * cond**2 * scale)
    # its solution is lstsq's for the kept unknowns (the marginal mean)
    z_ls = np.linalg.lstsq(A, y, rcond=None)[0]
    z = np.linalg.lstsq(Rk, out[:, -1], rcond=None)[0]
    assert np.linalg.norm(z - z_ls[keep]) <= 100 * EPS * cond * np.linalg.norm(z_ls)
    lead = srif.marginalise_leading(Rb, 2)  # leading unknowns: drop the triangle's rows
    z2 = srif.solve(lead[:, 2:-1], lead[:, -1])
    assert z2 is not None
    assert np.linalg.norm(z2 - z_ls[2:]) <= 100 * EPS * cond * np.linalg.norm(z_ls)


@pytest.mark.parametrize('seed', range(5))
def test_conditional_and_regularised_solves(seed: int) -> None:
    A, y, cond = problem(seed, 15, 6)
    Rb = factor(A, y, 0).Rb
    R, b = Rb[:, :-1], Rb[:, -1]
    rng = np.random.default_rng(seed + 100)
    z = rng.normal(size=6)
    fixed = A[:, [0, 1, 4, 5]] @ z[[0, 1, 4, 5]]
    expect = np.linalg.lstsq(A[:, 2:4], y - fixed, rcond=None)[0]
    got = srif.conditional(R, b, z, 2, 4)
    assert np.linalg.norm(got - expect) <= 100 * EPS * cond * np.linalg.norm(expect)
    # a prior on the last unknowns and a ridge on the first: lstsq of the stacked rows
    P = np.zeros((6, 7))
    P[3:, 3:6] = 0.5 * np.eye(3)
    P[3:, 6] = 0.5 * np.array([1.0, 2.0, 3.0])
    ridge = np.arange(3)
    got = srif.solve_regularised(R, b, P, ridge)
    rows = np.vstack((np.column_stack((A, y)), P))
    rows[A.shape[0] + ridge, ridge] = 1e-10 * max(float(np.abs(R).max()), 1.0)
    expect = np.linalg.lstsq(rows[:, :-1], rows[:, -1], rcond=None)[0]
    assert np.linalg.norm(got - expect) <= 100 * EPS * cond * np.linalg.norm(expect)


def test_rank_deficient_factor_has_no_solution() -> None:
    A, y, _ = problem(0, 3, 5)  # fewer rows than unknowns
    out = factor(A, y, 0)
    assert out.Rb.shape[0] == 3
    assert srif.solve(out.Rb[:, :-1], out.Rb[:, -1]) is None
    singular = np.triu(np.ones((3, 3)))
    singular[1, 1] = 0.0
    assert srif.covariance(singular, 0) is None
