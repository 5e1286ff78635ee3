"""The unknowns of the noisy-data estimator and where they sit (built once per estimator).

The separator after a pair is ``z = (ε_ξ, λ_{k+1}, θ)`` (``c = 2n + p`` columns): the next
state's whitened offset, the next costate and the free weights ``θ`` (``q`` without the
known element; with a known norm, ``q`` in the chart ``q_pivot = 1`` of a control weight,
eq. 17). A pair's rows have the columns ``[ε_x, ε_u | ε_ξ', λ', θ | rhs]``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from sioc_core.differences import partials

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from sioc_core.constraints import Normalization
    from sioc_core.models import Model

    Array = NDArray[np.float64]
    Index = NDArray[np.intp]

__all__ = ['Layout', 'control_pivot']


@dataclass(frozen=True, eq=False)
class Layout:
    """Dimensions, the chart of ``q`` and the noise of one estimator.

    Attributes
    ----------
    n, m, n_f : int
        State, control and feature dimensions.
    known : int
        The feature fixed internally (the normalisation's index, or a control pivot).
    value : float
        Its value (1 in the chart of a known norm).
    norm : float or None
        The known norm (eq. 17), else ``None``.
    free : ndarray of intp (p,)
        The other features.
    q0 : ndarray (n_f,)
        Every weight at ``value``: the centre of the linearisation's weak prior.
    sigma_x, sigma_u : ndarray (n,), (m,)
        Noise stds; ``sxu`` both, stacked.
    p, c : int
        Free weights; separator columns ``2n + p``.
    a_q : float
        The size of the known element: the scale of ``θ``.
    free_ix : tuple of ndarray
        ``np.ix_(free, free)``.
    """

    n: int
    m: int
    n_f: int
    known: int
    value: float
    norm: float | None
    free: Index
    q0: Array
    sigma_x: Array
    sigma_u: Array
    sxu: Array
    p: int
    c: int
    a_q: float
    free_ix: tuple[Index, ...]

    @classmethod
    def build(cls, model: Model, normalization: Normalization, sigma_x: Array,
              sigma_u: Array) -> Layout:
        """The layout of ``model`` under ``normalization`` (checked) and the noise."""
        n_f = model.n_f
        normalization.check(n_f)
        index = normalization.index
        norm = None if normalization.norm is None else float(normalization.norm)
        known = index if index is not None else control_pivot(model)
        value = float(normalization.value) if index is not None else 1.0
        free = np.array([i for i in range(n_f) if i != known], dtype=np.intp)
        p = int(free.shape[0])
        return cls(model.n, model.m, n_f, known, value, norm, free, np.full(n_f, value),
                   sigma_x, sigma_u, np.concatenate((sigma_x, sigma_u)), p, 2 * model.n + p,
                   abs(value), np.ix_(free, free))

    def q_of(self, z: Array) -> Array:
        """Full ``q`` (internal chart) from a separator solution ``z = (ε_ξ, λ, θ)``."""
        q = np.empty(self.n_f)
        q[self.known] = self.value
        q[self.free] = z[2 * self.n:]
        return q


def control_pivot(model: Model) -> int:
    """The feature fixed to 1 internally under a known norm: a control weight.

    The feature with the largest curvature in ``u`` (``‖∂²F_i/∂u²‖`` by central
    differences of ``Fu`` at the origin): its weight cannot be 0 in a non-degenerate
    problem (the stationarity would not determine ``u``).
    """
    x, u = np.zeros(model.n), np.zeros(model.m)
    d = partials(lambda uu: model.Fu(x, uu), u, np.full(model.m, model.fd_step))
    curv = np.zeros(model.n_f)
    for j in range(model.m):
        curv += np.abs(d[j][:, j])
    return int(np.argmax(curv))
