"""The paper's per-pair blocks carried from one pair to the next (eqs. 8, 9).

All estimators here work on the per-pair blocks of Cao, Luo, Quan 2023 (eqs. 7-9), in the
unknowns ``s_k = [λ_{k+1}; q] ∈ R^N``, ``N = n + n_f``::

    S_k = [fu(k)ᵀ  Fu(k)ᵀ]                  (m, N)  stationarity at k, eq. (7)
    M_k = [[fx(k)ᵀ, Fx(k)ᵀ], [0, I_{n_f}]]  (N, N)  M_k s_k = s_{k-1}, eq. (9)

:func:`propagate` rewrites constraints on ``s_{k-1}`` on ``s_k``; :func:`stacked_H` builds
the two-pair matrix ``H_k`` of eq. (8).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import NDArray

    Array = NDArray[np.float64]

__all__ = ['propagate', 'stacked_H']


def propagate(rows: Array, Mt: Array, n: int) -> Array:
    """``rows · M_k``: constraints on ``s_{k-1}`` rewritten on ``s_k`` (eq. 9).

    Parameters
    ----------
    rows : ndarray (r, N)
        Constraints on ``s_{k-1}``.
    Mt : ndarray (n, N)
        ``[fx(k)ᵀ Fx(k)ᵀ]``, the top block row of ``M_k``; its lower rows ``[0 I]`` carry
        the q-columns over unchanged.
    n : int
        State dimension.

    Returns
    -------
    ndarray (r, N)
        The same constraints on ``s_k``.
    """
    out = rows[:, :n] @ Mt
    out[:, n:] += rows[:, n:]
    return out


def stacked_H(S_prev: Array, Mt: Array, S: Array) -> Array:
    """``H_k = [S_{k-1} M_k; S_k]`` (2m, N), eq. (8).

    Parameters
    ----------
    S_prev, S : ndarray (m, N)
        ``S_{k-1}`` and ``S_k`` (eq. 7).
    Mt : ndarray (n, N)
        The top block row of ``M_k`` (eq. 9).
    """
    return np.vstack((propagate(S_prev, Mt, Mt.shape[0]), S))
