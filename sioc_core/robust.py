"""Noise-robust SIOC: the row form with a forgetting factor, accepted by the gap.

With noisy pairs the exact intersection of eqs. (8)-(16) is empty, so SIOC never
identifies; the paper names "the singular vector of the smallest singular value" as its
selection strategy. This estimator keeps the row form ``R_k = [β R_{k-1} M_k; S_k]``
(QR-compressed, a row ``j`` steps old weighs ``β^j``, so no cycle needs restarting), and
at every inactive pair publishes the minimiser of ``‖R_k s‖`` under the normalisation
(eq. 17) when the column-equilibrated gap ``σ_{N-1}/σ_N`` reaches ``gap_min``. Rows are
not rescaled, since a pair of large ``(x, u)`` has the better signal-to-noise ratio. An
active control drops the rows (eq. 18): on clipped-controller data the costate equation
fails at clipped steps. Comparisons with the other methods: ``docs/comparison.md``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from sioc_core.base import CycleEstimator
from sioc_core.baselines import solve_rows
from sioc_core.blocks import propagate
from sioc_core.linalg import inverse_column_norms, null_dimension, qr_r, singular_values, svd

if TYPE_CHECKING:
    from collections.abc import Mapping

    from numpy.typing import ArrayLike, NDArray

    from sioc_core.constraints import Box, Normalization
    from sioc_core.models import Model
    from sioc_core.records import Action, Estimate

    Array = NDArray[np.float64]

__all__ = ['RobustSIOC']

_BIG = 1e100


class RobustSIOC(CycleEstimator):
    r"""SIOC for noisy pairs: row form with forgetting, gap test, least-squares estimate.

    .. math::

        R_k = \operatorname{qr}\begin{bmatrix} \beta R_{k-1} M_k \\ S_k
        \end{bmatrix}, \qquad
        \hat s_k = \arg\min_s \|R_k s\| \ \text{under the normalisation}

    (eqs. 8, 9, 16 and 17), published when the column-equilibrated ``R_k`` has
    ``σ_{N-1}/σ_N ≥ gap_min``. Same interface and record as
    :class:`sioc_core.sioc.SIOC`; see the module docstring for the choices.

    Parameters
    ----------
    model, normalization, box
        As for :class:`sioc_core.sioc.SIOC`.
    forgetting : float
        ``β ∈ (0, 1]``; 1 keeps every row (no forgetting).
    gap_min : float
        Gap ``σ_{N-1}/σ_N`` that accepts an estimate (> 1; default 10).
    floor : float, optional
        Relative singular value below which values are rounding noise (default
        ``100 · N · eps``).
    solver : {'ls', 'svd'}
        Known element: constrained least squares (default) or the smallest singular
        vector scaled by the element. A known norm always uses the singular vector.

    Attributes
    ----------
    R : ndarray (r, N)
        Triangular factor of the weighted recent constraints on ``s_k`` (read only).
    window : float
        Effective window ``1/(1-β)`` in pairs (``inf`` for ``β = 1``; read only).

    Notes
    -----
    ``identified`` is true at every inactive pair that passes the gap test (each
    publishes a new ``q̂``); ``stats['sigma_ratio']`` is that ``σ_{N-1}/σ_N`` (at the
    null-space edge), ``stats['rel_residual']`` ``‖R_k v‖ / ‖R_k‖_F`` at the unit ``v``;
    ``steps_in_cycle`` is the number of pairs the estimate rests on, ``min(steps since
    the segment start, ⌈window⌉)``. ``certified`` follows the one
    certificate rule (:mod:`sioc_core.certificate`); this method supplies no error bound,
    so it is false.
    """

    method = 'robust'
    stats_keys = ('sigma_ratio', 'rel_residual')  # Estimate.stats (docs/comparison.md)
    noisy_data = True

    def __init__(self, model: Model, normalization: Normalization, box: Box | None = None,
                 forgetting: float = 0.95, gap_min: float = 10.0,
                 floor: float | None = None, solver: str = 'ls') -> None:
        if not 0.0 < forgetting <= 1.0:
            msg = f'forgetting must be in (0, 1], got {forgetting}'
            raise ValueError(msg)
        if solver not in ('ls', 'svd'):
            msg = f"solver must be 'ls' or 'svd', got {solver!r}"
            raise ValueError(msg)
        self.solver = solver
        self.forgetting = float(forgetting)
        self.window = math.inf if forgetting == 1.0 else 1.0 / (1.0 - forgetting)
        super().__init__(model, normalization, box, gap_min=gap_min, floor=floor)
        self._mask = np.triu(np.ones((self.N, self.N)))

    @classmethod
    def from_params(cls, model: Model, normalization: Normalization, box: Box | None,
                    params: Mapping[str, Any]) -> RobustSIOC:
        """``estimator.forgetting`` (else ``1 - 1/estimator.window``), ``robust_gap_min``."""
        beta = params['estimator.forgetting']
        if beta is None:
            window = int(params['estimator.window'])
            beta = 1.0 - 1.0 / window if window > 1 else 1.0
        est = cls(model, normalization, box, forgetting=float(beta),
                  gap_min=float(params['estimator.robust_gap_min']),
                  floor=params['estimator.floor'])
        est.apply_precision_params(params)
        return est

    def reset(self) -> None:
        """Forget everything: rows, previous pair and the latest estimate."""
        super().reset()
        self.R = np.zeros((0, self.N))  # R_k (r, N), r ≤ N
        self._steps = 0

    def break_sequence(self) -> None:
        """The next pair does not follow the last one: the rows are dropped."""
        super().break_sequence()
        self._steps = 0

    def update(self, x: ArrayLike, u: ArrayLike, step: int | None = None) -> Estimate:
        """Process the pair ``(x_k, u_k)`` and return what it produced.

        Never raises on noisy data and never publishes a non-finite ``q̂``; raises
        ``ValueError`` only for a pair of the wrong length or with NaN/Inf (state
        unchanged), like :meth:`sioc_core.sioc.SIOC.update`.
        """
        xa, ua, M_top, S = self.pair(x, u)
        label = self.label(step)
        interior = self.box.interior(ua)
        n, R = self.n, self.R
        prev, _S_prev = self.shift(S, interior)
        if not interior:  # eq. (18) skip; no constraint is carried across a clipped step
            self.R = np.zeros((0, self.N))
            self.h, self._steps, self.steps_in_cycle = None, 0, 0
            return self.record(label, 'skip', reason='u_k on a constraint')
        action: Action = 'intersect'
        if not prev:  # eq. (18) reinitialise: first pair, or u_{k-1} on a constraint
            R = np.zeros((0, self.N))
            self.h, self._steps = label, 0
            action = 'reinit'
        else:
            self._steps += 1
            if R.shape[0]:
                R = self.forgetting * propagate(R, M_top, n)  # R_{k-1} M_k, eq. (9)
        # H_k's new rows S_k, eq. (8), unscaled: under additive noise of fixed size a pair
        # of large (x, u) has the larger signal-to-noise ratio and weighs more
        stacked = np.vstack((R, S))
        R = qr_r(stacked, self._mask) if stacked.shape[0] > 1 else stacked
        scale = float(np.linalg.norm(R)) if R.size else 0.0
        if not math.isfinite(scale):
            R, scale = np.zeros((0, self.N)), 0.0
        elif scale > _BIG:  # β = 1 with growing M products: keep it finite
            R, scale = R / scale, 1.0
        self.R = R
        self.steps_in_cycle = (self._steps + 1 if math.isinf(self.window)
                               else min(self._steps + 1, math.ceil(self.window)))
        if R.shape[0] == 0 or scale == 0.0:
            return self.record(label, action, reason='no constraint yet')
        d = inverse_column_norms(R)
        Rd = R * d  # column equilibration D: null(R D) = D⁻¹ null(R)
        try:
            s = singular_values(Rd.copy(), self.N)
            dim, gap = null_dimension(s, self.gap_min, self.floor)
            if dim != 1 or not gap >= self.gap_min:
                why = (f'gap {gap:.3g} < gap_min' if dim == 1 else
                       'no common solution' if dim == 0 else f'null space of dimension {dim}')
                return self.record(label, action, dim=dim, stats=self.stats(gap), reason=why)
            features = self.model.F(xa, ua)
            if self.solver == 'ls':
                # min ‖R s‖ under the normalisation: constrained least squares for a known
                # element, the smallest right singular vector for a known norm (eq. 17)
                q, v, _ratio = solve_rows(R, n, self.normalization, features, 0.0)
            else:
                _u, _s, vt = svd(Rd)
                v = vt[-1] * d  # s = D y, y the right singular vector of σ_N, eq. (16)
                q = self.normalization.apply(v[n:], features)  # eq. (17)
        except np.linalg.LinAlgError:
            return self.record(label, action, reason='SVD did not converge')
        if q is None or v is None or not np.all(np.isfinite(q)):
            return self.record(label, action, dim=dim, stats=self.stats(gap),
                               reason='q cannot be normalised (known element is zero)')
        v = v / np.linalg.norm(v)
        residual = float(np.linalg.norm(R @ v) / scale)
        self.publish(q)
        return self.identified(label, action, statistic=gap, residual=residual,
                               spare=self.m * self.steps_in_cycle - (self.N - 1),
                               costate=v[:n] * (float(q @ v[n:]) / float(v[n:] @ v[n:])))
