"""``molloy2020``: Molloy, Ford, Perez, Automatica 120 (2020) (:mod:`sioc_core.baselines`)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from scipy.linalg import lu_factor, lu_solve

from sioc_core.base import CycleEstimator
from sioc_core.blocks import propagate
from sioc_core.errors import NotApplicableError
from sioc_core.linalg import EPS
from sioc_core.models import LinearModel

if TYPE_CHECKING:

    from numpy.typing import ArrayLike, NDArray

    from sioc_core.constraints import Box, Normalization
    from sioc_core.models import Model
    from sioc_core.records import Action, Estimate

    Array = NDArray[np.float64]

__all__ = ['Molloy2020']


class Molloy2020(CycleEstimator):
    r"""Online IOC of Molloy, Ford, Perez (Automatica 120, 2020).

    The costate is propagated *forward* from the cycle start ``h``: with
    ``z = s_h = [λ_{h+1}; q]`` and ``λ_{k+1} = L_k z``,

    .. math:: L_k = fx(k)^{-T} (L_{k-1} - [0\;\; Fx(k)^T]), \qquad L_h = [I\;\; 0]

    (the costate equation solved for ``λ_{k+1}``, which needs ``∂f/∂x`` invertible). At
    every inactive time the stationarity rows ``S_k [L_k; 0 I]`` enter the Gram matrix
    ``G = Σ rowsᵀ rows`` (N, N). Identified when the reduced matrix (``G`` without the
    row and column of the known weight, Jacobi-scaled to unit diagonal so the test does
    not depend on units) is positive definite, ``λ_min > pd_tol · λ_max``; then
    ``z_r = -G_rr⁻¹ G_rc · value``. With a known norm:
    when the second-smallest eigenvalue of ``G`` passes the same test, ``z`` is the
    eigenvector of the smallest.

    Parameters
    ----------
    model, normalization, box, max_cycle_steps, gap_min, floor
        As for :class:`sioc_core.sioc.SIOC`.
    pd_tol : float, optional
        Relative eigenvalue threshold of the positive-definiteness test; default
        ``sqrt(eps) ≈ 1.5e-8``. The Gram matrix squares the conditioning of the rows: the
        error of ``z`` grows like ``eps / (λ_min/λ_max)``, so a smaller threshold
        identifies sooner but less accurately (``docs/comparison.md``).
    inv_tol : float
        ``∂f/∂x`` counts as singular when ``σ_min/σ_max < inv_tol``.

    Raises
    ------
    NotApplicableError
        ``∂f/∂x`` is not invertible: at construction for a :class:`LinearModel`
        (e.g. paper simulation 2, rank-2 ``A``), else at the first pair where it is not.

    Notes
    -----
    ``dim`` is ``1 +`` the number of eigenvalues of the reduced Gram matrix below the
    threshold (the nullity of ``G`` for a generic known element); ``stats['margin']`` is
    the margin of the test, ``λ_min / (pd_tol · λ_max)`` (> 1: identified), and at an
    identification ``stats['rel_residual']`` is ``sqrt(zᵀGz) / (sqrt(tr G) ‖z‖)``.

    The forward map multiplies by ``fx⁻ᵀ`` at every pair: for a stable ``A`` it grows like
    ``|λ_min(A)|^{-k}`` and the new rows align with the fastest-decaying mode, so on
    stable systems the Gram matrix loses rank numerically after a few pairs (``dim`` rises
    again). Active controls: the costate map is propagated through them (the method
    assumes the trajectory is optimal *with* the constraint).
    """

    method = 'molloy2020'
    stats_keys = ('margin', 'rel_residual')  # Estimate.stats (docs/comparison.md)
    param_keys = (('pd_tol', 'estimator.pd_tol'), ('inv_tol', 'estimator.inv_tol'))

    def __init__(self, model: Model, normalization: Normalization, box: Box | None = None,
                 max_cycle_steps: int = 200, gap_min: float = 1e3, floor: float | None = None,
                 pd_tol: float | None = None, inv_tol: float = 1e-10) -> None:
        if not 0.0 < inv_tol < 1.0:
            msg = f'inv_tol must be in (0, 1), got {inv_tol}'
            raise ValueError(msg)
        self.inv_tol = float(inv_tol)
        self._fxT: Array | None = None
        self._lu: tuple[Array, Array] | None = None
        if isinstance(model, LinearModel):
            self._factor(model.A.T, 'construction (A of the linear system)')
        super().__init__(model, normalization, box, max_cycle_steps, gap_min, floor)
        self.pd_tol = float(pd_tol) if pd_tol is not None else math.sqrt(EPS)
        if not 0.0 < self.pd_tol < 1.0:
            msg = f'pd_tol must be in (0, 1), got {pd_tol}'
            raise ValueError(msg)

    def reset(self) -> None:
        """Forget everything: cycle, previous pair and the latest estimate."""
        super().reset()
        self.L = np.zeros((self.n, self.N))  # λ_{k+1} = L z (n, N)
        self.G = np.zeros((self.N, self.N))  # Gram matrix of the stationarity rows (N, N)

    def _factor(self, fxT: Array, where: str) -> tuple[Array, Array]:
        """LU of ``fx(k)ᵀ`` (cached while ``∂f/∂x`` does not change); refuse if singular."""
        if self._lu is not None and self._fxT is not None and np.array_equal(fxT, self._fxT):
            return self._lu
        s = np.linalg.svd(fxT, compute_uv=False)
        ratio = float(s[-1] / s[0]) if s[0] > 0.0 else 0.0
        if not ratio >= self.inv_tol:
            rank = int(np.count_nonzero(s > max(fxT.shape) * EPS * s[0]))
            msg = (f'molloy2020 needs ∂f/∂x invertible (it propagates the costate forward, '
                   f'λ_(k+1) = (∂f/∂x)^-T (λ_k - ∂F/∂x^T q)); at {where} ∂f/∂x has rank '
                   f'{rank} of {fxT.shape[0]} (σ_min/σ_max = {ratio:.1e} < inv_tol = '
                   f'{self.inv_tol:g}); use method rows, paper, jin2021 or batch')
            raise NotApplicableError(msg)
        self._fxT = fxT.copy()
        self._lu = lu_factor(self._fxT)
        return self._lu

    def _restart(self, M_top: Array, S: Array, S_prev: Array, prev: bool | None,
                 interior: bool, label: int) -> None:
        """New cycle at this pair: ``z = s_k``, keeping this and the previous stationarity."""
        self.L = np.zeros((self.n, self.N))
        self.L[:, :self.n] = np.eye(self.n)
        self.G = np.zeros((self.N, self.N))
        self.h, self.steps_in_cycle = label, 0
        if interior:
            self.G += S.T @ S
        if prev:  # stationarity at k-1 on s_k: S_{k-1} M_k, eq. (8) first block row
            rows = propagate(S_prev, M_top, self.n)
            self.G += rows.T @ rows
            self.h, self.steps_in_cycle = label - 1, 1

    def update(self, x: ArrayLike, u: ArrayLike, step: int | None = None) -> Estimate:
        """Process the pair ``(x_k, u_k)``; see the class docstring.

        Raises
        ------
        NotApplicableError
            ``∂f/∂x`` is singular at this pair (state unchanged).
        ValueError
            Wrong length or non-finite values (state unchanged).
        """
        xa, ua, M_top, S = self.pair(x, u)
        n = self.n
        prev = self.prev_interior
        start = prev is None or self.h is None
        if not start:
            lu = self._factor(M_top[:, :n], f'step {self.k if step is None else step}')
        label = self.label(step)
        interior = self.box.interior(ua)
        S_prev = self.S_prev
        self.S_prev, self.prev_interior = S, interior
        if start:
            self._restart(M_top, S, S_prev, None, interior, label)
        else:
            X = self.L.copy()
            X[:, n:] -= M_top[:, n:]
            # the forward map grows like ‖fx⁻ᵀ‖^k: overflow is caught below (restart)
            with np.errstate(over='ignore', invalid='ignore'):
                self.L = lu_solve(lu, X, check_finite=False)  # L_k = fx⁻ᵀ(L_{k-1} - [0 Fxᵀ])
                self.steps_in_cycle += 1
                if interior:
                    rows = S[:, :n] @ self.L  # S_k [L_k; 0 I]: stationarity on z
                    rows[:, n:] += S[:, n:]
                    self.G += rows.T @ rows
        action: Action = 'intersect' if interior else 'skip'
        if not np.any(self.G):
            return self.record(label, action, reason='u_k on a constraint' if not interior
                               else 'no constraint')
        if not np.all(np.isfinite(self.G)):
            self._restart(M_top, S, S_prev, prev, interior, label)
            return self.record(label, action, reason='Gram matrix overflowed: restarted')
        q, z, dim, margin = self._solve(xa, ua)
        if q is not None and z is not None and interior:
            self.publish(q)
            residual = float(math.sqrt(max(float(z @ self.G @ z), 0.0))
                             / max(math.sqrt(float(np.trace(self.G)))
                                   * float(np.linalg.norm(z)),
                                   EPS))
            steps = self.steps_in_cycle
            costate = self.L @ z  # λ_{k+1} = L_k z
            self._restart(M_top, S, S_prev, prev, interior, label)
            return self.identified(label, action, statistic=margin, residual=residual, steps=steps,
                                   spare=self.m * (steps + 1) - (self.N - 1),
                                   costate=costate)
        if self.steps_in_cycle >= self.max_cycle_steps:
            est = self.record(label, action, dim=dim, stats=self.stats(margin),
                              reason='max_cycle_steps: restarted')
            self._restart(M_top, S, S_prev, prev, interior, label)
            return est
        return self.record(label, action, dim=dim, stats=self.stats(margin),
                           reason='reduced Gram matrix not positive definite')

    def _solve(self, x: Array, u: Array) -> tuple[Array | None, Array | None, int, float]:
        """PD test of the reduced Gram matrix and its minimiser ``z``."""
        N = self.N
        diag = np.diag(self.G)
        dg = 1.0 / np.sqrt(np.where(diag > 0.0, diag, 1.0))
        G = self.G * dg[:, None] * dg[None, :]  # Jacobi scaling G̃ = D G D (unit diagonal)
        if self.normalization.index is not None:
            c = self.n + self.normalization.index
            others = np.r_[0:c, c + 1:N]
            w, V = np.linalg.eigh(G[np.ix_(others, others)])  # reduced Gram matrix G̃_rr
            top = self.pd_tol * w[-1]
            dim = 1 + int(np.count_nonzero(w <= top))
            margin = float(w[0] / top) if top > 0.0 else 0.0
            if not w[0] > top:
                return None, None, dim, margin
            b = G[others, c] * (self.normalization.value / dg[c])
            z = np.empty(N)
            # z_r = -G_rr⁻¹ G_rc · value = -D_r G̃_rr⁻¹ G̃_rc · value / d_c
            z[others] = -dg[others] * (V @ ((V.T @ b) / w))
            z[c] = self.normalization.value
        else:
            w, V = np.linalg.eigh(G)
            top = self.pd_tol * w[-1]
            dim = max(1, int(np.count_nonzero(w <= top)))
            margin = float(w[1] / top) if top > 0.0 else 0.0
            if not w[1] > top:
                return None, None, dim, margin
            z = dg * V[:, 0]
        if not np.all(np.isfinite(z)):
            return None, None, dim, margin
        q = self.normalization.apply(z[self.n:], self.model.F(x, u))
        return q, z, dim, margin
