"""``jin2021``: Jin, Kulić, Mou, Hirche, IJRR 40 (2021) (see :mod:`sioc_core.baselines`)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from sioc_core.base import CycleEstimator
from sioc_core.baselines.rows import residual, solve_rows
from sioc_core.blocks import propagate
from sioc_core.linalg import inverse_column_norms, null_dimension, singular_values

if TYPE_CHECKING:

    from numpy.typing import ArrayLike, NDArray

    from sioc_core.constraints import Box, Normalization
    from sioc_core.models import Model
    from sioc_core.records import Estimate

    Array = NDArray[np.float64]

__all__ = ['Jin2021']


class Jin2021(CycleEstimator):
    r"""Recovery-matrix IOC of Jin, Kulić, Mou, Hirche (IJRR 2021).

    The recovery matrix of the segment starting at ``t`` grows by one block per pair,
    as in the authors' public code (``H1 ← [H1 + H2 ∂φ/∂xᵀ; ...]``,
    ``H2 ← [H2 ∂f/∂xᵀ; ...]``), here in the unknowns ``s_k``:

    .. math:: H(t, l+1) = [H(t, l);\; S_{t+l-1}]\, M_{t+l}

    (the stationarity of pair ``k-1`` enters when pair ``k`` arrives, through the
    costate equation at ``k``). Identified when ``H`` has at least ``N`` rows,
    ``κ = σ_{N-1}/σ_N ≥ γ`` (``γ = 45`` in the authors' code) and ``σ_{N-1} ≥ floor·σ_1``
    (their noise-free rank condition ``rank H = N-1``: without it, on exact data, the
    ratio of two rounding-level values passes ``γ`` by chance), singular values taken of
    the column-equilibrated ``H`` (unit-invariant, as for every method here); the weights
    minimise
    ``‖H s‖`` under the normalisation (their ``SolveH``, with our normalisation in place
    of their sum-to-one constraint). ``H`` is kept whole (``m·l × N``), as in the method.

    Parameters
    ----------
    model, normalization, box, max_cycle_steps, gap_min, floor
        As for :class:`sioc_core.sioc.SIOC`; ``gap_min`` and ``floor`` only set the
        reported ``dim``.
    gamma : float
        Threshold ``γ`` of ``κ``.

    Notes
    -----
    ``dim`` is the null dimension of ``H`` by :func:`sioc_core.linalg.null_dimension`;
    ``stats['kappa']`` is ``κ`` (0 while ``H`` has fewer than ``N`` rows) and, at an
    identification, ``stats['rel_residual']`` is ``‖H v‖ / (‖H‖_F ‖v‖)``.
    """

    method = 'jin2021'
    stats_keys = ('kappa', 'rel_residual')  # Estimate.stats (docs/comparison.md)
    param_keys = (('gamma', 'estimator.gamma'),)

    def __init__(self, model: Model, normalization: Normalization, box: Box | None = None,
                 max_cycle_steps: int = 200, gap_min: float = 1e3, floor: float | None = None,
                 gamma: float = 45.0) -> None:
        if not gamma > 1.0:
            msg = f'gamma must be greater than 1, got {gamma}'
            raise ValueError(msg)
        self.gamma = float(gamma)
        super().__init__(model, normalization, box, max_cycle_steps, gap_min, floor)

    def reset(self) -> None:
        """Forget everything: cycle, previous pair and the latest estimate."""
        super().reset()
        self.H = np.zeros((0, self.N))  # recovery matrix on s_k (m·l, N)

    def _restart(self, M_top: Array, S_prev: Array, prev: bool | None, label: int) -> None:
        """New segment at pair k-1: ``H = S_{k-1} M_k`` (or empty)."""
        if prev:
            self.H = propagate(S_prev, M_top, self.n)
            self.h, self.steps_in_cycle = label - 1, 1
        else:
            self.H = np.zeros((0, self.N))
            self.h, self.steps_in_cycle = label, 0

    def update(self, x: ArrayLike, u: ArrayLike, step: int | None = None) -> Estimate:
        """Process the pair ``(x_k, u_k)``; see the class docstring."""
        xa, ua, M_top, S = self.pair(x, u)
        label = self.label(step)
        interior = self.box.interior(ua)
        prev = self.prev_interior
        S_prev = self.S_prev
        self.S_prev, self.prev_interior = S, interior
        if not interior:  # the segment ends: no costate equation across a clipped step
            self.H = np.zeros((0, self.N))
            self.h, self.steps_in_cycle = None, 0
            return self.record(label, 'skip', reason='u_k on a constraint')
        if not prev or self.h is None:
            self.H = np.zeros((0, self.N))
            self.h, self.steps_in_cycle = label, 0
            return self.record(label, 'reinit', reason='first pair of a segment')
        # H(t, l+1) = [H(t, l); S_{k-1}] M_k
        self.H = propagate(np.vstack((self.H, S_prev)), M_top, self.n)
        self.steps_in_cycle += 1
        s = singular_values(self.H * inverse_column_norms(self.H), self.N)
        if not np.all(np.isfinite(s)):
            self._restart(M_top, S_prev, prev, label)
            return self.record(label, 'intersect', reason='recovery matrix overflowed')
        dim, _gap = null_dimension(s, self.gap_min, self.floor)
        kappa = 0.0
        if self.H.shape[0] >= self.N:  # rank N-1 needs at least N rows (their r < c → 0)
            kappa = float(s[-2] / s[-1]) if s[-1] > 0.0 else math.inf
        # noise-free rank condition rank H = N-1: σ_{N-1} is signal, not rounding
        if kappa >= self.gamma and s[-2] >= self.floor * s[0]:
            q, v, _ratio = solve_rows(self.H, self.n, self.normalization,
                                      self.model.F(xa, ua), 0.0)
            steps = self.steps_in_cycle
            H = self.H
            self._restart(M_top, S_prev, prev, label)
            if q is not None and v is not None:
                self.publish(q)
                return self.identified(label, 'intersect', statistic=kappa, residual=residual(H, v),
                                       spare=H.shape[0] - (self.N - 1), costate=v[:self.n],
                                       steps=steps)
            return self.record(label, 'intersect', dim=dim, stats=self.stats(kappa), steps=steps,
                               reason='κ ≥ γ but q cannot be normalised: restarted')
        if self.steps_in_cycle >= self.max_cycle_steps:
            est = self.record(label, 'intersect', dim=dim, stats=self.stats(kappa),
                              reason='max_cycle_steps: restarted')
            self._restart(M_top, S_prev, prev, label)
            return est
        return self.record(label, 'intersect', dim=dim, stats=self.stats(kappa),
                           reason=f'κ = {kappa:.3g} < γ' if kappa < self.gamma else
                           'σ_(N-1) at rounding level: rank H < N-1')
