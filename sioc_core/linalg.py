"""Small dense linear-algebra kernels used by the estimators.

They call LAPACK directly (``scipy.linalg.lapack``): at the paper's size (8 columns)
numpy's wrappers cost more than the factorisations themselves.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy.linalg import blas, lapack

if TYPE_CHECKING:
    from numpy.typing import NDArray

    Array = NDArray[np.float64]

__all__ = ['EPS', 'TINY', 'complement', 'inverse_column_norms', 'matlab_rank', 'null_basis',
           'null_dimension', 'qr_r',
           'singular_values', 'svd', 'unit']

EPS = float(np.finfo(float).eps)
TINY = float(np.finfo(float).tiny)


def qr_r(a: Array, mask: Array | None = None) -> Array:
    """Triangular factor ``R`` of ``a = Q R`` (Householder), shape ``(min(rows, cols), cols)``.

    ``RᵀR = aᵀa``, so ``R`` keeps the row space and null space of ``a``. ``mask`` may be
    a precomputed ``np.triu(np.ones((cols, cols)))`` (faster than ``np.triu``).
    """
    qr, _tau, _work, info = lapack.dgeqrf(a)
    if info != 0:  # pragma: no cover - only for invalid arguments
        msg = f'dgeqrf failed (info={info})'
        raise np.linalg.LinAlgError(msg)
    rows = min(a.shape)
    out: Array = np.triu(qr[:rows]) if mask is None else qr[:rows] * mask[:rows]
    return out


def singular_values(a: Array, size: int) -> Array:
    """Singular values of ``a`` in decreasing order, padded with zeros to ``size``.

    ``a`` may be overwritten: pass a scratch array.

    A matrix with fewer rows than columns has ``cols - rows`` zero singular values
    that LAPACK does not return; the padding puts them back.
    """
    # overwrite_a: the caller's scratch copy; Fortran-ordered input avoids another copy
    _u, s, _vt, info = lapack.dgesvd(a, compute_uv=0, overwrite_a=1)
    if info != 0:
        msg = f'dgesvd did not converge (info={info})'
        raise np.linalg.LinAlgError(msg)
    out: Array = s if s.shape[0] >= size else np.concatenate((s, np.zeros(size - s.shape[0])))
    return out


def svd(a: Array) -> tuple[Array, Array, Array]:
    """Full SVD ``a = U diag(s) Vᵀ``; returns ``(U, s, Vt)`` with square ``U`` and ``Vt``."""
    u, s, vt, info = lapack.dgesdd(a, compute_uv=1, full_matrices=1)
    if info != 0:
        msg = f'dgesdd did not converge (info={info})'
        raise np.linalg.LinAlgError(msg)
    return u, s, vt


def null_dimension(s: Array, gap_min: float, floor: float) -> tuple[int, float]:
    """Numerical null-space dimension from a singular-value gap.

    Parameters
    ----------
    s : ndarray, shape (N,)
        Singular values in decreasing order (zeros included).
    gap_min : float
        Smallest ratio ``σ_r / σ_{r+1}`` accepted as the edge of the null space.
    floor : float
        Smallest relative singular value ``σ_r / σ_1`` that counts as signal: ratios
        between values below it are rounding noise and never define the edge.

    Returns
    -------
    dim : int
        ``N - r`` for the lowest split ``r`` whose gap is at least ``gap_min`` with
        ``σ_r / σ_1 ≥ floor``. Without such a split: the number of values below
        ``floor`` (a fixed-tolerance fallback, flagged by a ``gap`` below ``gap_min``);
        0 means the constraints have no common solution.
    gap : float
        The ratio ``σ_r / σ_{r+1}`` at the chosen split (``inf`` for an exact zero); for
        ``dim == 1`` it is ``σ_{N-1} / σ_N``, the confidence of an identification.
    """
    t = s.tolist()  # a Python loop beats numpy's per-call cost at these sizes
    size = len(t)
    if size == 0 or t[0] <= 0.0:
        return size, float('inf')
    top = floor * t[0]
    for r in range(size - 1, 0, -1):  # from the bottom: the lowest clear edge wins
        upper, lower = t[r - 1], t[r]
        if upper >= top and upper >= gap_min * lower:
            return size - r, upper / lower if lower > 0.0 else float('inf')
    dim = sum(1 for v in t if v < top)
    if dim in (0, size):
        return dim, 1.0
    r = size - dim
    return dim, t[r - 1] / t[r] if t[r] > 0.0 else float('inf')


def inverse_column_norms(a: Array) -> Array:
    """``1/‖a_j‖`` per column (1 for a zero column): the column equilibration ``D``."""
    d = np.sqrt(np.einsum('ij,ij->j', a, a))
    out: Array = 1.0 / np.where(d > 0.0, d, 1.0)
    return out


def unit(a: Array) -> Array:
    """``a / ‖a‖_F`` (``a`` itself if zero); BLAS ``nrm2`` is cheap at these sizes."""
    norm = blas.dnrm2(a.ravel())
    return a / norm if norm > 0.0 else a


def matlab_rank(s: Array, shape: tuple[int, int]) -> int:
    """MATLAB's ``rank`` tolerance, ``max(size) · eps(σ_1)`` (the paper used MATLAB)."""
    if s.size == 0:
        return 0
    return int(np.count_nonzero(s > max(shape) * EPS * s[0]))


def null_basis(a: Array) -> Array:
    """Orthonormal basis of ``null(a)``, as columns (MATLAB's rank tolerance)."""
    _u, s, vt = svd(a)
    return vt[matlab_rank(s, a.shape):].T


def complement(a: Array) -> Array:
    """Orthonormal basis of the orthogonal complement of ``span(a)`` (the paper's ``null``)."""
    if a.shape[1] == 0:
        return np.eye(a.shape[0])
    u, s, _vt = svd(a)
    return u[:, matlab_rank(s, a.shape):]
