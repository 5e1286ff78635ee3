"""The pair factor: one pair's rows on the prior, triangularised (one small QR).

Columns ``[ε_x, ε_u | ε_ξ', λ', θ | rhs]``::

    stationarity   [Hux σ_x, Huu σ_u | 0, fuᵀ, FuᵀE | ·] · W      (u_k interior, eq. 7)
    dynamics       [−fx σ_x, −fu σ_u | σ_x, 0, 0 | ·] · W
    prior          [R | b] · G: λ_k = Fxᵀq + fxᵀλ' + Hxx Δx + Hxu Δu substituted (eq. 6)
    measurement    [I, I | 0 | 0]

The rows below the triangle are the pair's innovation; the first ``n + m`` rows give its
smoothed values by back substitution.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from sioc_core.noisy.srif import absorb, marginalise, marginalise_leading

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from sioc_core.noisy.layout import Layout
    from sioc_core.noisy.linearisation import Linearisation
    from sioc_core.noisy.pair import Pair

    Array = NDArray[np.float64]

__all__ = ['PairFactor']


class PairFactor:
    """Builds and absorbs the rows of one pair (see the module docstring)."""

    def __init__(self, layout: Layout, lin: Linearisation) -> None:
        self.lay, self.lin = layout, lin
        n, m, c, p = layout.n, layout.m, layout.c, layout.p
        cols = n + m + c + 1
        self.mask = np.triu(np.ones((c, c + 1)))
        self.meas = np.zeros((n + m, cols))
        self.meas[np.arange(n + m), np.arange(n + m)] = 1.0
        G = np.zeros((c + 1, cols))
        G[np.arange(n), np.arange(n)] = 1.0  # the prior's ε_ξ is the new ε_x (+ shift)
        G[2 * n + np.arange(p), 3 * n + m + np.arange(p)] = 1.0  # θ
        G[c, -1] = 1.0  # b
        lin.setup(G)
        self.G = G  # every entry that varies is rewritten per pair

    def step(self, Rb: Array, f_prev: Array | None, e: Pair) -> None:
        """Absorb pair ``e`` into the prior ``Rb = [R | b]`` at its linearisation point.

        Sets ``e.Rb``, ``e.elim``, ``e.e2``, ``e.dof``. A pair that starts a sequence
        gets no state or costate prior (only ``θ``'s rows); an active pair (eq. 18) gets
        the prior with ``λ_k`` integrated out: it is not linked to ``λ_{k+1}``.
        """
        lay = self.lay
        n, m = lay.n, lay.m
        cols = n + m + lay.c + 1
        if e.start:
            Rb = marginalise_leading(Rb, 2 * n)
        elif not e.interior and Rb.shape[0]:
            Rb = marginalise(Rb, n, 2 * n)
        r = Rb.shape[0]
        ms = m if e.interior else 0
        rows = ms + n + r + n + m
        A = np.empty((rows, cols), order='F')
        G = self.G
        shift = (np.zeros(n) if f_prev is None or e.start
                 else (e.y - f_prev) / lay.sigma_x)
        self.lin.blocks(e, shift, A, G, ms)
        if r:
            np.matmul(Rb, G, out=A[ms + n:ms + n + r])
        A[ms + n + r:] = self.meas if e.wt is None else self.meas * e.wt[:, None]
        e.elim, e.Rb, e.e2, e.dof = absorb(A, n + m, self.mask)
