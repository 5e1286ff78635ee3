"""``batch``: the finite-horizon PMP of Molloy, Ford, Perez (Automatica 87, 2018) over a window."""

from __future__ import annotations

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

__all__ = ['BatchPMP']


class BatchPMP(CycleEstimator):
    r"""Batch PMP IOC (Molloy, Ford, Perez, Automatica 87, 2018) over a sliding window.

    The stationarity rows of the last ``window`` pairs, each rewritten on the newest
    unknowns ``s_k`` through the costate equations (``R ← R M_k``, then ``S_k``
    appended; a pair whose control is on a bound empties the window), are stacked and

    .. math:: \hat s = \arg\min_s \|R s\| \ \text{under the normalisation}

    is solved afresh at every pair (:func:`solve_rows`). Identified whenever the
    minimiser is unique: the reduced equilibrated matrix has full column rank
    (``σ_min/σ_max ≥ floor``). Memory and work grow with the window (``m·W × N``).

    Parameters
    ----------
    model, normalization, box, max_cycle_steps, gap_min, floor
        As for :class:`sioc_core.sioc.SIOC` (``max_cycle_steps`` unused: the window
        bounds the data).
    window : int
        Number of most recent pairs ``W``.

    Notes
    -----
    ``dim`` is the null dimension of the equilibrated ``R`` by
    :func:`sioc_core.linalg.null_dimension`; ``stats['sigma_ratio']`` is its ``σ_{N-1}/σ_N``
    (at the null-space edge), ``stats['rel_residual']`` ``‖R v‖ / (‖R‖_F ‖v‖)``;
    ``steps_in_cycle`` is the number of pairs in the window.
    """

    method = 'batch'
    stats_keys = ('sigma_ratio', 'rel_residual')  # Estimate.stats (docs/comparison.md)
    param_keys = (('window', 'estimator.window'),)

    def __init__(self, model: Model, normalization: Normalization, box: Box | None = None,
                 max_cycle_steps: int = 200, gap_min: float = 1e3, floor: float | None = None,
                 window: int = 20) -> None:
        if window < 1:
            msg = f'window must be 1 or greater, got {window}'
            raise ValueError(msg)
        self.window = int(window)
        super().__init__(model, normalization, box, max_cycle_steps, gap_min, floor)

    def reset(self) -> None:
        """Forget everything: window, previous pair and the latest estimate."""
        super().reset()
        self.R = np.zeros((0, self.N))  # stacked stationarity rows on s_k (r, N)
        self._origin = np.zeros(0, dtype=int)  # sequence index of each row's pair
        self._seq = -1  # index of the current pair in its sequence

    def break_sequence(self) -> None:
        """The next pair does not follow the last one: the window is emptied."""
        super().break_sequence()
        self._seq = -1

    def update(self, x: ArrayLike, u: ArrayLike, step: int | None = None) -> Estimate:
        """Process the pair ``(x_k, u_k)``; see the class docstring."""
        xa, ua, M_top, S = self.pair(x, u)
        label = self.label(step)
        interior = self.box.interior(ua)
        self.prev_interior = interior
        if not interior:  # the window ends: no costate equation across a clipped step
            self.break_sequence()
            self.R = np.zeros((0, self.N))
            self._origin = np.zeros(0, dtype=int)
            return self.record(label, 'skip', reason='u_k on a constraint')
        if self._seq < 0:
            self.R = np.zeros((0, self.N))
            self._origin = np.zeros(0, dtype=int)
            self.h = label
        else:
            self.R = propagate(self.R, M_top, self.n)  # rows on s_{k-1} → rows on s_k
        self._seq += 1
        self.R = np.vstack((self.R, S))  # stationarity at k, eq. (7)
        self._origin = np.concatenate((self._origin, np.full(S.shape[0], self._seq)))
        keep = self._origin > self._seq - self.window
        if not np.all(keep):
            self.R, self._origin = self.R[keep], self._origin[keep]
        self.steps_in_cycle = min(self._seq + 1, self.window)
        if not np.all(np.isfinite(self.R)):
            self.break_sequence()
            return self.record(label, 'intersect', reason='rows overflowed: window emptied')
        sv = singular_values(self.R * inverse_column_norms(self.R), self.N)
        dim, gap = null_dimension(sv, self.gap_min, self.floor)
        q, v, _ratio = solve_rows(self.R, self.n, self.normalization, self.model.F(xa, ua),
                                  self.floor)
        if q is None or v is None:
            return self.record(label, 'intersect', dim=dim, stats=self.stats(gap),
                               reason='minimiser not unique')
        self.publish(q)
        return self.identified(label, 'intersect', dim=dim, statistic=gap,
                               residual=residual(self.R, v),
                               spare=self.R.shape[0] - (self.N - 1), costate=v[:self.n])
