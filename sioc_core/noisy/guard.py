r"""The certificate's jump guard: an estimate that jumps without an alarm is not certified.

Consecutive estimates of one segment share their data: for nested least squares the
difference ``Δ = q̂_k − q̂_{k−1}`` has covariance ``C_{k−1} − C_k ⪯ C_{k−1}``, so
``d² = Δᵀ C_{k−1}⁺ Δ`` is stochastically below ``χ²_p`` (``p`` free weights) while the
noise model holds. Once the segment has settled, a ``d²`` above the ``1 − tuning.alpha``
quantile of ``χ²_p`` (the change test's level) without a detected change is a burst the
model does not explain (heavy tails, a misdeclared noise, a wrong mode entered): one of
the two estimates is wrong and the window cannot tell which. The certificate is withdrawn
until the estimate agrees again with the one before the jump (``(q̂ − q̂_ref)ᵀ (C + C_ref)⁺
(q̂ − q̂_ref)`` below that quantile) or a detected change restarts the segment. Only
``certified`` and its reason change, never the estimate.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from scipy import special

from sioc_core.certificate import Verdict

if TYPE_CHECKING:
    from numpy.typing import NDArray

    Array = NDArray[np.float64]

__all__ = ['JumpGuard']


def _mahalanobis(d: Array, C: Array) -> float:
    """``dᵀ C⁺ d`` (``C`` singular along a known weight or the norm's direction)."""
    return float(d @ np.linalg.pinv(C, hermitian=True) @ d)


class JumpGuard:
    """The jump test on consecutive published estimates, and the certificate it gates.

    Parameters
    ----------
    p : int
        Free weights (the rank of the published covariance).
    alpha : float
        Level of the jump test (``tuning.alpha``).
    """

    __slots__ = ('limit', 'prev', 'ref', 'size')

    def __init__(self, p: int, alpha: float) -> None:
        self.limit = float(special.chdtri(max(p, 1), alpha))
        self.prev: tuple[Array, Array] | None = None  # last published q̂ and C
        self.ref: tuple[Array, Array] | None = None  # the estimate before a pending jump
        self.size = 0.0  # the last jump, in stds (sqrt d²)

    def check(self, verdict: Verdict, q: Array, C: Array, *, armed: bool) -> Verdict:
        """The certificate for the published ``(q, C)``; jumps count once ``armed`` (settled)."""
        prev, self.prev = self.prev, (q, C)
        if armed and prev is not None:
            d2 = _mahalanobis(q - prev[0], prev[1])
            if d2 > self.limit:
                self.size = math.sqrt(d2)
                if self.ref is None:
                    self.ref = prev
        if self.ref is not None and _mahalanobis(q - self.ref[0], C + self.ref[1]) <= self.limit:
            self.ref = None  # back where it was before the jump
        if self.ref is None or not verdict.certified:
            return verdict
        return Verdict(False, f'the estimate jumped by {self.size:.3g} std without a detected '
                              'change (not settled)')
