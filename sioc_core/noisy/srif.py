"""A small square-root information filter kernel (Bierman; GTSAM's Gaussian factors).

A Gaussian on unknowns ``z`` is held as ``[R | b]``: the negative log-likelihood is
``½‖R z − b‖²`` (plus a constant), ``R`` upper triangular. Everything the estimator does
with it is one of:

- :func:`absorb`: stack new rows under the factor and re-triangularise (one Householder
  QR), eliminating the leading unknowns; what falls below the triangle is the innovation;
- :func:`marginalise` / :func:`marginalise_leading`: integrate unknowns out (the Schur
  complement, done by a QR);
- :func:`solve`, :func:`solve_regularised`, :func:`conditional`, :func:`back_substitute`:
  the maximum-likelihood values, all or some given the others;
- :func:`covariance`: the marginal covariance of the trailing unknowns.

Each is checked against ``numpy.linalg.lstsq`` on the stacked rows (test/core/noisy/test_srif.py).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from scipy.linalg import lapack

if TYPE_CHECKING:
    from numpy.typing import NDArray

    Array = NDArray[np.float64]
    Index = NDArray[np.intp]

__all__ = ['Absorbed', 'absorb', 'back_substitute', 'conditional', 'covariance',
           'marginalise', 'marginalise_leading', 'solve', 'solve_regularised', 'triangle']


class Absorbed(NamedTuple):
    """The factor after :func:`absorb`.

    Attributes
    ----------
    elim : ndarray (k, cols)
        The eliminated unknowns' rows (upper triangle; below it Householder data): the
        conditional of the eliminated unknowns given the rest.
    Rb : ndarray (r, c + 1)
        ``[R | b]`` of the remaining unknowns (``r ≤ c``).
    e2 : float
        Innovation: the squared residual the new rows add at the optimum.
    dof : int
        Its degrees of freedom (rows beyond the unknowns).
    """

    elim: Array
    Rb: Array
    e2: float
    dof: int


def triangle(a: Array) -> Array:
    """Upper-triangular factor of ``a`` (Householder QR), ``min(rows, cols)`` rows."""
    qr = lapack.dgeqrf(a, overwrite_a=1)[0]
    rows = min(a.shape)
    return np.triu(qr[:rows])


def absorb(A: Array, k: int, mask: Array) -> Absorbed:
    """Triangularise the rows ``A = [columns of k eliminated unknowns, c kept | rhs]``.

    ``A`` (Fortran order) is overwritten. ``mask`` is ``triu(ones(c, c + 1))``.
    """
    rows = A.shape[0]
    c = A.shape[1] - 1 - k
    qr = lapack.dgeqrf(A, overwrite_a=1)[0]
    elim = qr[:k]  # upper triangle (dtrtrs reads only that) and the rest of its rows
    kept = min(rows, k + c) - k
    Rb = qr[k:k + kept, k:] * mask[:kept]
    if rows > k + c:
        return Absorbed(elim, Rb, float(qr[k + c, -1] ** 2), rows - (k + c))
    return Absorbed(elim, Rb, 0.0, 0)


def marginalise(Rb: Array, lo: int, hi: int) -> Array:
    """``[R | b]`` with the unknowns ``lo:hi`` integrated out (their columns zero)."""
    width = hi - lo
    A = np.hstack((Rb[:, lo:hi], Rb[:, :lo], Rb[:, hi:]))
    rest = triangle(np.asfortranarray(A))[width:]
    out = np.zeros((rest.shape[0], Rb.shape[1]))
    out[:, :lo] = rest[:, width:width + lo]
    out[:, hi:] = rest[:, width + lo:]
    return out


def marginalise_leading(Rb: Array, k: int) -> Array:
    """``[R | b]`` (upper triangular) with its first ``k`` unknowns integrated out."""
    return Rb[k:]


def solve(R: Array, b: Array) -> Array | None:
    """The maximum-likelihood ``z`` (``None`` while ``R`` is rank-deficient)."""
    if R.shape[0] < R.shape[1]:
        return None
    z, info = lapack.dtrtrs(R, b)[:2]
    if info != 0 or not np.isfinite(z).all():
        return None
    return np.asarray(z, dtype=float)


def solve_regularised(R: Array, b: Array, prior: Array, ridge: Index) -> Array:
    """``z`` of the factor with the rows ``prior = [P | p]`` and a tiny ridge on ``ridge``.

    The ridge is ``1e-10 · max(|R|, 1)``: far below the data, it only makes every
    direction solvable.
    """
    c = R.shape[1]
    r = R.shape[0]
    A = np.empty((r + c, c + 1), order='F')
    A[:r, :c] = R
    A[:r, c] = b
    A[r:] = prior
    A[r + ridge, ridge] = 1e-10 * max(float(np.abs(R).max()) if r else 1.0, 1.0)
    qr = lapack.dgeqrf(A, overwrite_a=1)[0]
    z = lapack.dtrtrs(qr[:c, :c], qr[:c, c])[0]  # reads the upper triangle only
    return np.asarray(z, dtype=float)


def conditional(R: Array, b: Array, z: Array, lo: int, hi: int) -> Array:
    """``z[lo:hi]`` that minimises ``‖R z − b‖`` with the other entries of ``z`` fixed."""
    if R.shape[0] == 0:
        return np.asarray(z[lo:hi], dtype=float)
    rest = b - R[:, :lo] @ z[:lo] - R[:, hi:] @ z[hi:]
    sol = np.linalg.lstsq(R[:, lo:hi], rest, rcond=None)[0]
    return np.asarray(sol, dtype=float)


def back_substitute(elim: Array, k: int, z: Array) -> Array:
    """The eliminated unknowns of :func:`absorb` given the kept ones ``z``."""
    c = z.shape[0]
    out = lapack.dtrtrs(elim[:, :k], elim[:, -1] - elim[:, k:k + c] @ z)[0]
    return np.asarray(out, dtype=float)


def covariance(R: Array, lo: int) -> Array | None:
    """Marginal covariance of the unknowns ``lo:`` of a square upper-triangular ``R``.

    ``None`` when that block is singular.
    """
    Ti, info = lapack.dtrtri(R[lo:, lo:])
    if info != 0 or not np.all(np.isfinite(Ti)):
        return None
    return np.asarray(Ti @ Ti.T, dtype=float)
