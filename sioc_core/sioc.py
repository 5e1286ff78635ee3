r"""Sequential Inverse Optimal Control (SIOC): the paper's estimator, eqs. (7)-(18).

Cao, Luo, Quan, "Sequential Inverse Optimal Control of Discrete System", CoDIT 2023.
The module follows the paper: per-pair blocks (7)-(9), the possible-solution spaces and
their intersection (10)-(16) — literally (:class:`PaperIntersection`) or in the
equivalent row form (:class:`RowIntersection`) — scale and sign (17), constraints (18).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from scipy.linalg import blas, lapack

from sioc_core.base import CycleEstimator
from sioc_core.blocks import stacked_H
from sioc_core.certificate import Theorem1Monitor, error_bound
from sioc_core.linalg import (
    TINY,
    complement,
    inverse_column_norms,
    null_basis,
    null_dimension,
    qr_r,
    singular_values,
    svd,
    unit,
)
from sioc_core.models import LinearModel

if TYPE_CHECKING:
    from collections.abc import Mapping

    from numpy.typing import ArrayLike, NDArray

    from sioc_core.constraints import Box, Normalization
    from sioc_core.models import Model
    from sioc_core.records import Estimate

    Array = NDArray[np.float64]
    Method = Literal['rows', 'paper']

__all__ = ['SIOC', 'PaperIntersection', 'RowIntersection']


class PaperIntersection:
    """The intersection ``Ω_{h:i}`` of the possible-solution spaces, as eqs. (10)-(16) say.

    ``Omega`` (N, d) is a basis of ``Ω_{h:i}`` at the cycle start h; ``Mbar`` is
    ``M̄_{h:i}``, rescaled to unit norm after each product (its span is unchanged).
    """

    def __init__(self, n: int, size: int, gap_min: float, floor: float) -> None:
        self.n, self.N, self.gap_min, self.floor = n, size, gap_min, floor
        self.Omega = np.zeros((size, 0))
        self.Mbar = np.eye(size)
        self.Y = np.zeros((0, size))
        self._s = np.zeros(size)

    def start(self, H: Array) -> None:
        """A new cycle at h: ``Ω_{h:h} = span(Θ_h)``, ``Θ_h = I − H_h⁺H_h`` (eq. 11)."""
        self.Omega = null_basis(H)
        self.Mbar = np.eye(self.N)
        self.Y = complement(self.Omega).T
        self._s = singular_values(self.Y.copy(), self.N)

    def intersect(self, M_top: Array, S: Array, H: Array | None) -> None:
        """``Ω_{h:i} = Ω_{h:i-1} ∩ span(Φ_{h(i)})`` (eqs. 10-16)."""
        del S
        if H is None:
            msg = 'the paper method needs H_i'
            raise ValueError(msg)
        M = np.eye(self.N)
        M[:self.n] = M_top  # M_i, eq. (9)
        self.Mbar = unit(self.Mbar @ M)  # M̄_{h:i} = M̄_{h:i-1} M_i, eq. (10)
        Theta = np.eye(self.N) - np.linalg.pinv(H) @ H  # Θ_i = I − H_i⁺H_i, eq. (11)
        Phi = self.Mbar @ Theta  # Φ_{h(i)} = M̄_{h:i} Θ_i: s_h ∈ span(Φ_{h(i)}), eq. (12)
        # Y = [null(Ω_{h:i-1})ᵀ; null(Φ_{h(i)})ᵀ] and Ω_{h:i} = null(Y), eq. (16);
        # its dimension falls while Ω_{h:i-1} ⊄ span(Φ_{h(i)}), eqs. (13)-(15)
        self.Y = np.vstack((complement(self.Omega).T, complement(Phi).T))
        _u, s, vt = svd(self.Y)
        self._s = np.concatenate((s, np.zeros(self.N - s.shape[0])))
        dim, _gap = null_dimension(self._s, self.gap_min, self.floor)
        self.Omega = vt[self.N - dim:].T

    def spectrum(self) -> Array:
        """Singular values of ``Y`` (eq. 16), zeros included."""
        return self._s

    def decomposition(self) -> tuple[Array, Array, Array]:
        """``(σ, Vᵀ, 1)`` of ``Y``: its last right vector spans ``Ω = null(Y)``, eq. (16)."""
        _u, sv, vt = svd(self.Y)
        return np.concatenate((sv, np.zeros(self.N - sv.shape[0]))), vt, np.ones(self.N)


class RowIntersection:
    """The same intersection in row form: ``s_i ∈ null(R_i)``, ``R_i = [R_{i-1} M_i; H_i]``.

    Constraints on ``s_h`` pulled back by ``M̄`` (eqs. 10, 12) are constraints on ``s_i``
    pushed forward, so ``Ω`` never needs a basis: ``R`` is the triangular QR factor of
    the stacked rows (``RᵀR`` preserved), at most ``N × N``, at unit Frobenius norm. Within
    a cycle ``H_i``'s first block row ``S_{i-1} M_i`` already lies in the row space of
    ``R_{i-1} M_i``, so only ``S_i`` is appended. Columns are equilibrated once per cycle:
    ``R̃ = R D`` with ``D`` the inverse column norms of the first ``H`` (λ-columns are
    O(‖B‖), q-columns O(‖x‖)); in these units ``M̃ = D⁻¹ M D`` keeps ``M``'s block form.
    """

    def __init__(self, n: int, size: int) -> None:
        self.n, self.N = n, size
        self.R = np.zeros((0, size))  # R̃ (r, N)
        self._mask = np.triu(np.ones((size, size)))
        self._M = np.eye(size)  # M̃_i; its lower block rows [0 I] never change
        self._d = np.ones(size)  # diagonal of D
        self._ratio = np.ones((n, size))  # d_j / d_i: top block of M̃ = M_top * ratio

    def start(self, H: Array) -> None:
        """A new cycle at h: ``R_h = H_h`` equilibrated (``null(H_h) = span(Θ_h)``, eq. 11)."""
        self._d = d = inverse_column_norms(H)
        self._ratio = d[None, :] / d[:self.n, None]
        self.R = unit(qr_r(unit(H * d), self._mask))

    def intersect(self, M_top: Array, S: Array, H: Array | None) -> None:
        """``R_i = [R_{i-1} M_i; S_i]``, QR-compressed (the rows of eqs. 8-16)."""
        del H
        R, M = self.R, self._M
        r, m = R.shape[0], S.shape[0]
        np.multiply(M_top, self._ratio, out=M[:self.n])  # M̃_i = D⁻¹ M_i D, eq. (9)
        stacked = np.empty((r + m, self.N))
        np.matmul(R, M, out=stacked[:r])  # R̃_{i-1} M̃_i: Ω_{h:i-1} on s_i, eqs. (10), (12)
        new = stacked[r:]
        np.multiply(S, self._d, out=new)  # S_i D: H_i's new rows, eq. (8)
        new *= 1.0 / blas.dnrm2(new.ravel())  # unit weight, like R's
        stacked *= 1.0 / blas.dnrm2(stacked.ravel())  # ‖R‖_F = ‖stacked‖_F: R stays unit
        qr = lapack.dgeqrf(stacked, overwrite_a=1)[0]  # null(R_i) = Ω_{h:i} on s_i, eq. (16)
        rows = min(r + m, self.N)
        self.R = qr[:rows] * self._mask[:rows]

    def spectrum(self) -> Array:
        """Singular values of ``R̃`` (``σ(R̃ᵀ) = σ(R̃)``), zeros included."""
        return singular_values(self.R.T.copy(order='F'), self.N)

    def decomposition(self) -> tuple[Array, Array, Array]:
        """``(σ, Vᵀ, d)`` of the equilibrated factor; ``s = D v`` for its vectors."""
        _u, sv, vt = svd(self.R)
        return np.concatenate((sv, np.zeros(self.N - sv.shape[0]))), vt, self._d


class SIOC(CycleEstimator):
    r"""Online SIOC estimator: feed one pair at a time with :meth:`update`.

    Recovers ``q`` in the cost :math:`\sum_k q^T F(x_k, u_k)` from observed optimal pairs.

    Parameters
    ----------
    model, normalization, box, max_cycle_steps, gap_min, floor
        As for :class:`sioc_core.base.CycleEstimator`.
    method : {'rows', 'paper'}
        ``rows`` (default): :class:`RowIntersection`; ``paper``: :class:`PaperIntersection`.
    max_error : float
        At dimension 1 the cycle ends and the next restarts from this step (as the paper
        does); the estimate is published only if its first-order rounding error bound
        (:func:`sioc_core.certificate.error_bound`) is at most this (``inf``: always).

    Attributes
    ----------
    omega : RowIntersection or PaperIntersection
        The current cycle's intersection (read only).
    theorem1 : Theorem1Monitor
        The certificate's per-cycle check of Theorem 1 (read only).
    """

    method = 'rows'

    def __init__(self, model: Model, normalization: Normalization, box: Box | None = None,
                 method: Method = 'rows', max_cycle_steps: int = 200, gap_min: float = 1e3,
                 floor: float | None = None, max_error: float = 1e-6) -> None:
        if method not in ('rows', 'paper'):
            msg = f"method must be 'rows' or 'paper', got {method!r}"
            raise ValueError(msg)
        if not max_error > 0.0:
            msg = f'max_error must be positive, got {max_error}'
            raise ValueError(msg)
        self.method = method  # the instance's numerics
        self.max_error = float(max_error)
        # linear models copy x and u into the rows: finite pairs give finite rows
        self._rows_finite = (type(model).stage_rows is LinearModel.stage_rows
                             and getattr(model, 'kind', '') == 'diagonal')
        super().__init__(model, normalization, box, max_cycle_steps, gap_min, floor)

    @classmethod
    def from_params(cls, model: Model, normalization: Normalization, box: Box | None,
                    params: Mapping[str, Any]) -> SIOC:
        """``estimator.method`` (rows | paper), the cycle keys and ``estimator.max_error``."""
        est = cls(model, normalization, box, method=params['estimator.method'] or 'rows',
                  max_error=float(params['estimator.max_error']), **cls.cycle_params(params))
        est.apply_precision_params(params)
        return est

    def reset(self) -> None:
        """Forget everything: cycle, previous pair and the latest estimate."""
        super().reset()
        self.omega: RowIntersection | PaperIntersection = (
            RowIntersection(self.n, self.N) if self.method == 'rows'
            else PaperIntersection(self.n, self.N, self.gap_min, self.floor))
        self.theorem1 = Theorem1Monitor(self.model, self.certificate_rule.rank_tol)
        self.rows = 0  # stationarity rows of the cycle (check 3): H_h's 2m, m per step
        self._cycle_precision = 0.0  # largest declared relative precision of its pairs

    @property
    def R(self) -> Array:
        """``rows``: triangular factor of the cycle's constraints on ``s_k`` (read only)."""
        return self.omega.R if isinstance(self.omega, RowIntersection) else np.zeros((0, self.N))

    def update(self, x: ArrayLike, u: ArrayLike, step: int | None = None) -> Estimate:
        """Process the pair ``(x_k, u_k)`` and return what it produced.

        Raises
        ------
        ValueError
            Wrong length or non-finite values; the estimator state is unchanged.
        """
        xa, ua, M_top, S = self.pair(x, u, self._rows_finite)  # eqs. (7), (9)
        label = self.label(step)
        interior = self.box.interior(ua)
        prev_interior, S_prev = self.shift(S, interior)
        # eq. (18): skip / reinitialise / intersect
        if not interior:
            self.end_cycle()
            return self.record(label, 'skip', reason='u_k on a constraint')
        if prev_interior is not True:
            self.end_cycle()
            return self.record(label, 'reinit', reason='first pair of a sequence'
                               if prev_interior is None else 'u_{k-1} was on a constraint')
        if self.h is None:
            H_k = stacked_H(S_prev, M_top, S)  # eq. (8)
            self._start(H_k, label)
            H: Array | None = H_k
            reason = 'cycle starts'
        else:  # Ω_{h:k} = Ω_{h:k-1} ∩ span(Φ_{h(k)}); the row form needs no H_k here
            H = stacked_H(S_prev, M_top, S) if self.method == 'paper' else None
            self.omega.intersect(M_top, S, H)
            self.steps_in_cycle += 1
            self.rows += self.m
            reason = 'intersected'
        self._cycle_precision = max(self._cycle_precision, self.dynamics.relative(xa, ua))
        dim, gap = null_dimension(self.omega.spectrum(), self.gap_min, self.floor)
        self.theorem1.observe(dim, xa, ua, M_top, S)
        if dim > 1 and self.steps_in_cycle < self.max_cycle_steps:
            return self.record(label, 'intersect', dim=dim, stats=self.stats(gap), reason=reason)
        spare, need = self.rows - (self.N - 1), self.certificate_rule.spare_min
        if dim == 1 and gap >= self.gap_min and spare < need \
                and self.steps_in_cycle < self.max_cycle_steps:  # check 3: one more pair
            return self.record(label, 'intersect', dim=dim, stats=self.stats(gap),
                               reason=f'dimension 1, waiting for spare rows ({spare} of {need})')
        if dim == 1 and gap >= self.gap_min:
            est = self._identify(label, gap, xa, ua)
        else:
            est = self.record(label, 'intersect', dim=dim, stats=self.stats(gap), reason=(
                'empty intersection: restarted' if dim == 0 else
                'no clear gap: restarted' if dim == 1 else 'max_cycle_steps: restarted'))
        # the next cycle starts from this step's own H_k, as the paper does
        self._start(stacked_H(S_prev, M_top, S) if H is None else H, label)
        return est

    def _start(self, H: Array, step: int) -> None:
        self.omega.start(H)
        self.theorem1.start()
        self.h, self.steps_in_cycle = step, 0
        self.rows = H.shape[0]  # H_h's 2m rows
        self._cycle_precision = 0.0 if self._pair is None else self.dynamics.relative(*self._pair)

    def _identify(self, label: int, gap: float, x: Array, u: Array) -> Estimate:
        """Scale and sign the 1-D intersection (eq. 17); publish it if its bound allows."""
        sv, vt, d = self.omega.decomposition()
        d = d / d.max()  # D up to scale (s and the bound do not depend on it): no overflow
        v = vt[-1] * d  # s_k (rows) or s_h (paper) up to scale: V_n of eq. (16)
        v /= np.linalg.norm(v)
        residual = float(sv[-1] / max(np.sqrt(sv @ sv), TINY))
        q = self.normalization.apply(v[self.n:], self.model.F(x, u))  # eq. (17)
        if q is None:
            return self.record(label, 'intersect', dim=1, stats=self.stats(gap, residual),
                               reason='dimension 1 but the known element of q is zero there')
        rule, spare = self.certificate_rule, self.rows - (self.N - 1)
        precision = self._seen_precision = max(  # check 9: the sequence's largest
            rule.precision(residual, spare, self._cycle_precision), self._seen_precision)
        bound = error_bound(sv, vt, d, v, q, self.normalization, self.n)
        precision *= self.agreement(q, rule.scaled_bound(bound, precision))  # check 4
        scaled = rule.scaled_bound(bound, precision)
        if scaled > self.max_error:
            return self.record(label, 'intersect', dim=1, stats=self.stats(gap, residual),
                               error_bound=scaled, reason=f'dimension 1, not published: error '
                               f'bound {scaled:.1e} > max_error (precision {precision:.1e})')
        self.publish(q)
        vq, rows = v[self.n:], self.method == 'rows' and self.feasibility.controls is None
        costate = v[:self.n] * (float(q @ vq) / float(vq @ vq)) if rows else None  # λ_{k+1}
        return self.identified(label, 'intersect', statistic=gap, residual=residual,
                               error_bound=bound, monitor=self.theorem1, spare=spare,
                               costate=costate, precision=precision,
                               declared_precision=self._cycle_precision)
