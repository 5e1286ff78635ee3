"""The least-squares step the peers share: the normalised null vector of stacked rows."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from sioc_core.linalg import EPS, inverse_column_norms, svd

if TYPE_CHECKING:

    from numpy.typing import NDArray

    from sioc_core.constraints import Normalization

    Array = NDArray[np.float64]

__all__ = ['residual', 'solve_rows']


def residual(R: Array, v: Array) -> float:
    """``‖R v‖ / (‖R‖_F ‖v‖)``."""
    return float(np.linalg.norm(R @ v)) / max(float(np.linalg.norm(R) * np.linalg.norm(v)), EPS)


def solve_rows(R: Array, n: int, normalization: Normalization, features: Array,
               floor: float) -> tuple[Array | None, Array | None, float]:
    r"""Minimise ``‖R s‖`` under the normalisation (eq. 17), columns equilibrated.

    Known element ``q[i] = value``: the constrained least-squares problem

    .. math:: \min_s \|R s\| \quad \text{s.t.} \quad s_{n+i} = \text{value}

    (Molloy et al. 2018; Jin et al.'s ``SolveH``). Known norm: the right singular vector
    of the smallest singular value, scaled and signed by :class:`Normalization`.

    Parameters
    ----------
    R : ndarray (r, N)
        Stacked constraints on ``s = [λ; q]``.
    n : int
        State dimension (``s[:n]`` is the costate).
    normalization : Normalization
    features : ndarray (n_f,)
        ``F(x_k, u_k)`` of the current pair (sign of the known-norm solution).
    floor : float
        Smallest relative singular value of the equilibrated (reduced) matrix that
        counts as full rank.

    Returns
    -------
    q : ndarray (n_f,) or None
        ``None`` when the solution is not unique (rank test failed) or not normalisable.
    s : ndarray (N,) or None
        The full minimiser (``q = s[n:]``).
    ratio : float
        ``σ_min/σ_max`` of the matrix whose rank decides uniqueness.
    """
    N = R.shape[1]
    if normalization.index is not None:
        c = n + normalization.index
        others = np.r_[0:c, c + 1:N]
        A = R[:, others]
        if A.shape[0] < N - 1:
            return None, None, 0.0
        d = inverse_column_norms(A)
        b = -normalization.value * R[:, c]
        # min ‖A z + R_c·value‖, z = D y: equilibrated least squares
        y, _res, _rank, sv = np.linalg.lstsq(A * d, b, rcond=None)
        ratio = float(sv[-1] / sv[0]) if sv[0] > 0.0 else 0.0
        if not ratio >= floor:
            return None, None, ratio
        s = np.empty(N)
        s[others] = y * d
        s[c] = normalization.value
    else:
        d = inverse_column_norms(R)
        _u, sv, vt = svd(R * d)
        sv = np.concatenate((sv, np.zeros(N - sv.shape[0])))
        ratio = float(sv[-2] / sv[0]) if sv[0] > 0.0 else 0.0
        if not ratio >= floor:  # null space of dimension > 1
            return None, None, ratio
        s = vt[-1] * d  # s = D y, y the right singular vector of σ_N
    if not np.all(np.isfinite(s)):
        return None, None, ratio
    q = normalization.apply(s[n:], features)
    if q is None:
        return None, None, ratio
    alpha = float(q @ s[n:]) / float(s[n:] @ s[n:])  # the scale and sign q was given
    return q, s * alpha, ratio
