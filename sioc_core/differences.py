"""Central differences: the one definition every finite-difference derivative uses.

A derivative along coordinate ``j`` is ``(g(z + h_j e_j) − g(z − h_j e_j)) / (2 h_j)``,
with the step relative to the coordinate, ``h_j = step · max(1, |z_j|)``
(:func:`relative_steps`), or any steps the caller gives. The function ``g`` may return
an array of any shape: :func:`partials` stacks the derivatives along a new first axis,
:func:`jacobian` puts them last (for a vector ``g``, the usual ``(len(g), len(z))``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Callable

    from numpy.typing import ArrayLike, NDArray

    Array = NDArray[np.float64]

__all__ = ['jacobian', 'partials', 'relative_steps']


def relative_steps(z: Array, step: float) -> Array:
    """``h_j = step · max(1, |z_j|)``: a step relative to each coordinate, never below ``step``."""
    return np.asarray(step * np.maximum(1.0, np.abs(np.asarray(z, dtype=float))), dtype=float)


def partials(fun: Callable[[Array], ArrayLike], z: Array, steps: Array) -> Array:
    """Central-difference derivatives of ``fun`` along each coordinate of ``z``.

    Parameters
    ----------
    fun : callable
        ``fun(z)`` returns an array of any fixed shape ``S``.
    z : ndarray (p,)
        The point.
    steps : ndarray (p,)
        Absolute step per coordinate (e.g. :func:`relative_steps`).

    Returns
    -------
    ndarray (p, *S)
        Entry ``j`` is ``(fun(z + h_j e_j) − fun(z − h_j e_j)) / (2 h_j)``.
    """
    out: list[Array] = []
    for j in range(z.shape[0]):
        h = float(steps[j])
        zp, zm = z.copy(), z.copy()
        zp[j] += h
        zm[j] -= h
        out.append((np.asarray(fun(zp), dtype=float) - np.asarray(fun(zm), dtype=float))
                   / (2.0 * h))
    return np.stack(out, axis=0)


def jacobian(fun: Callable[[Array], ArrayLike], z: Array, step: float) -> Array:
    """Jacobian of a vector function by central differences, shape ``(len(fun(z)), len(z))``.

    Steps relative to the coordinates (:func:`relative_steps`).
    """
    return np.ascontiguousarray(np.moveaxis(partials(fun, z, relative_steps(z, step)), 0, -1))
