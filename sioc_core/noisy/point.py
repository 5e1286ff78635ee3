"""The model at one linearisation point, and what is kept of a pair to get there."""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from sioc_core.hamiltonian import Slopes

    Array = NDArray[np.float64]

__all__ = ['Point', 'Prepared']


class Point(NamedTuple):
    """The model at one linearisation point.

    ``fx, fu``: the dynamics' Jacobians; ``FxT, FuT``: the features' (transposed);
    ``Hxx, Hux, Huu``: the Hessian of ``H = q̂ᵀF + λ̂ᵀf``; ``f``: ``f(x̂, û)``.
    """

    fx: Array
    fu: Array
    FxT: Array
    FuT: Array
    Hxx: Array
    Hux: Array
    Huu: Array
    f: Array


class Prepared(NamedTuple):
    """What :class:`Taylor` keeps of one pair, computed once at its measurement.

    ``slopes``: the Jacobians and their central differences
    (:class:`~sioc_core.hamiltonian.Slopes`); ``f0 = f(y, w)``.
    """

    slopes: Slopes
    f0: Array
