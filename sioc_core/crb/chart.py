"""The chart of the normalisation (eq. 17): the free directions of ``q`` and back.

With a known element ``q_i = value`` the free coordinates are the other weights; with a
known norm, coordinates ``a`` of the tangent space of the sphere at ``q₀``, mapped back by
``q = norm · (q₀ + T a)/‖q₀ + T a‖``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from sioc_core.errors import SiocError

if TYPE_CHECKING:
    from numpy.typing import ArrayLike, NDArray

    from sioc_core.constraints import Normalization

    Array = NDArray[np.float64]

__all__ = ['chart', 'chart_jacobian', 'norm_of', 'normalise', 'tangent_basis']

def tangent_basis(normalization: Normalization, q: ArrayLike) -> Array:
    """Columns spanning the free directions of ``q`` under the normalisation (eq. 17).

    Known element ``i``: the unit vectors ``e_j``, ``j ≠ i``. Known norm: an orthonormal
    basis of ``q^⊥`` (the tangent space of the sphere at ``q``).

    Returns
    -------
    T : ndarray (n_f, n_f - 1)
    """
    qa = np.asarray(q, dtype=float)
    size = qa.shape[0]
    if normalization.index is not None:
        return np.delete(np.eye(size), normalization.index, axis=1)
    _u, _s, vt = np.linalg.svd(qa[None, :])
    return np.asarray(vt[1:].T, dtype=float)


def norm_of(normalization: Normalization) -> float:
    """The known norm of ``q`` (a :class:`SiocError` when the normalisation has none)."""
    if normalization.norm is None:
        msg = 'normalization has no norm'
        raise SiocError(msg)
    return float(normalization.norm)


def normalise(normalization: Normalization, q: ArrayLike) -> Array:
    """``q`` scaled to the normalisation: known element ``= value``, or norm ``= norm``.

    Raises
    ------
    SiocError
        When the known element of ``q`` is zero (or ``q`` is zero).
    """
    qa = np.asarray(q, dtype=float)
    if normalization.index is not None:
        pivot = float(qa[normalization.index])
        if pivot == 0.0:
            msg = 'q has a zero known element: it cannot be normalised'
            raise SiocError(msg)
        return np.asarray(qa * (normalization.value / pivot), dtype=float)
    size = float(np.linalg.norm(qa))
    if size == 0.0:
        msg = 'q is zero: it cannot be normalised'
        raise SiocError(msg)
    return np.asarray(qa * (norm_of(normalization) / size), dtype=float)


def chart(normalization: Normalization, q0: Array, T: Array, a: Array) -> Array:
    """``q`` at free coordinates ``a``: ``q0 + T a``, put back on the sphere for a norm."""
    v = q0 + T @ a
    if normalization.norm is not None:
        v = v * (norm_of(normalization) / float(np.linalg.norm(v)))
    return np.asarray(v, dtype=float)


def chart_jacobian(normalization: Normalization, q0: Array, T: Array, a: Array) -> Array:
    """``∂q/∂a`` of :func:`chart`, shape (n_f, n_f − 1)."""
    if normalization.norm is None:
        return T
    v = q0 + T @ a
    nv = float(np.linalg.norm(v))
    w = v / nv
    return np.asarray((norm_of(normalization) / nv) * (T - np.outer(w, w @ T)), dtype=float)
