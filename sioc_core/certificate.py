"""The certificate of an SIOC identification: when may an estimate be trusted.

Cao, Luo, Quan (CoDIT 2023) identify ``q`` when the intersection ``Ω_{h:i}`` of the
cycle's possible-solution spaces (eqs. 12-16) has dimension one; Theorem 1 gives rank
conditions under which every step of a cycle shrinks ``Ω``. An identification is
**certified** when all the checks below pass (:meth:`CertificateRule.verdict`):

0. **numerics** — the estimator is the row form (``method='rows'``). The paper's own
   numerics (``'paper'``: bases of complements with MATLAB's rank tolerance, eq. 16)
   make discrete rank decisions that no perturbation bound of the final ``Y`` sees:
   measured on random systems, some of its clean-gap, tiny-bound estimates were off by
   5e-2. They are never certified.
0. **range** — the pairs at the cycle's start and at the identification have their
   largest entry within ``[1e-140, 1e140]``: beyond, squares and products of the data
   leave the normal floating-point range and the rank decisions lose their meaning
   (measured: at ``|x| ≈ 1e-166`` a clean-gap estimate was 100 % wrong).
1. **rank** — the cycle's constraints have numerical rank exactly ``N - 1``: the gap
   ``σ_{N-1}/σ_N`` is at least ``gap_min`` (with ``σ_{N-1}`` above the rounding floor,
   which :func:`sioc_core.linalg.null_dimension` already demands), so ``dim Ω = 1``
   is a clear decision.
2. **consistency** — ``residual = σ_N / ‖R‖_F ≤ residual_factor · floor``: noiseless
   optimal data satisfy every constraint of the cycle up to rounding; noise or a wrong
   model shows here.
3. **Theorem 1** — no step of the cycle contradicts Theorem 1, checked numerically by
   :class:`Theorem1Monitor`: at every step ``i`` where the theorem's hypotheses hold —
   Assumption 1 (``fx`` invertible), ``Fu(i)ᵀ`` of full rank ``m``, and either (a)
   ``fu(j)ᵀ`` of full rank for all ``h ≤ j < i`` or (b) ``Σ_j (m − rank fu(j)ᵀ) < N_z(i)``
   — the numerical dimension of ``Ω`` must have fallen (while it was above one). A
   promised fall that did not happen means the rank decisions of the cycle are not
   reliable. ``N_z(i)``, the rank of ``H_i``, is replaced by its lower bound ``m``
   (``rank S_i = m`` when ``Fu(i)ᵀ`` has full rank), so (b) is claimed conservatively.
4. **conditioning** — ``safety · error_bound ≤ tolerance``: the first-order bound on
   ``‖q̂ − q‖/‖q‖`` from rounding-level perturbations of the constraints (see
   :class:`sioc_core.records.Estimate`), with a safety factor (measured on random
   systems with noiseless data (:func:`sioc_core.simulate.reference_lqr`) the error never exceeded
   1.02 × the bound, inside the range of check 0; README, "Numerical trust").
   For noisy data of known relative precision ``δ`` the bound is scaled by ``δ / eps``.

Ranks are numerical: ``rank X = #{σ_j(X) > rank_tol · σ_1(X)}``. The promise (tested
by ``test/test_properties.py``): on noiseless data a certified estimate is within
``tolerance`` (relative) of the weights that generated the data.

Cost: for :class:`~sioc_core.models.LinearModel` the Jacobians ``fx = A`` and ``fu = B``
are constant and checked once; with diagonal features ``Fu(i)ᵀ = [0 diag(u_i)]``, whose
rank is read off ``u_i``. Other models pay one small SVD per Jacobian and step.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from sioc_core.linalg import EPS
from sioc_core.models import LinearModel

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from sioc_core.constraints import Normalization
    from sioc_core.models import Model

    Array = NDArray[np.float64]

__all__ = ['RANGE', 'CertificateRule', 'Theorem1Monitor', 'Verdict', 'error_bound',
           'numerical_rank']

#: Largest entry of a pair that keeps its squares and products well inside the normal
#: floating-point range (check 0, "range").
RANGE = (1e-140, 1e140)


def numerical_rank(a: Array, rank_tol: float) -> int:
    """``#{σ_j > rank_tol · σ_1}``: rank with a relative tolerance (0 for a zero matrix)."""
    if a.size == 0:
        return 0
    s = np.linalg.svd(a, compute_uv=False)
    if not s[0] > 0.0:
        return 0
    return int(np.count_nonzero(s > rank_tol * s[0]))


class Verdict(NamedTuple):
    """Outcome of the certificate: ``certified`` and, when not, the first failed check."""

    certified: bool
    reason: str


@dataclass(frozen=True)
class CertificateRule:
    """The documented certificate rule (module docstring); its numbers.

    Parameters
    ----------
    tolerance : float
        Relative error a certified estimate is promised not to exceed (noiseless data).
    safety : float
        ``error_bound`` must be below ``tolerance / safety``.
    residual_factor : float
        ``residual`` must be below ``residual_factor · floor`` (the estimator's floor).
    rank_tol : float
        Relative tolerance of the numerical ranks of Theorem 1's matrices.
    data_precision : float
        Relative precision of the observed pairs; the default, machine epsilon, means
        noiseless data. ``error_bound`` is computed for rounding-level perturbations, so
        check 3 scales it by ``data_precision / eps`` (first order) for noisy data.
    """

    tolerance: float = 1e-6
    safety: float = 2.0
    residual_factor: float = 1e3
    rank_tol: float = 1e-8
    data_precision: float = EPS

    def verdict(self, gap: float | None, residual: float | None, bound: float | None,
                gap_min: float, floor: float, theorem1_violations: int,
                method: str = 'rows', in_range: bool = True) -> Verdict:
        """Apply the checks 0-4 of the module docstring, in that order.

        Every method is judged by this one rule: a method that cannot supply what a check
        needs (the row form's error bound and Theorem 1 monitor) is not certified, and
        the verdict says so.
        """
        if method != 'rows' or bound is None:
            return Verdict(False, f'numerics: {method!r} has no valid error bound (only the '
                                  'row form supplies the bound and the Theorem 1 monitor)')
        if not in_range:
            return Verdict(False, f'range: pair magnitudes outside [{RANGE[0]:g}, '
                                  f'{RANGE[1]:g}]')
        if gap is None or not gap >= gap_min:
            return Verdict(False, f'rank: gap {gap} < gap_min {gap_min:g}')
        if residual is None or not residual <= self.residual_factor * floor:
            return Verdict(False, f'consistency: residual {residual} > '
                                  f'{self.residual_factor * floor:.1e}')
        if theorem1_violations:
            return Verdict(False, f'Theorem 1: {theorem1_violations} step(s) of the cycle '
                                  'did not shrink the intersection')
        scale = self.safety * max(1.0, self.data_precision / EPS)
        if not bound * scale <= self.tolerance:
            return Verdict(False, f'conditioning: error bound {bound} > '
                                  f'{self.tolerance / scale:.1e}')
        return Verdict(True, 'certified')

    def with_precision(self, data_precision: float) -> CertificateRule:
        """The same rule for data of relative precision ``data_precision``."""
        return replace(self, data_precision=float(data_precision))


class Theorem1Monitor:
    """Per-cycle check that the numerical dimensions agree with Theorem 1.

    Feed it :meth:`start` when a cycle (re)starts and :meth:`observe` after every
    dimension decision of the cycle (the start's included). State: the previous
    dimension, the rank deficit ``Σ_j (m − rank fu(j)ᵀ)`` and whether every ``fu(j)ᵀ``
    had full rank, and the count of violations (read only).

    Parameters
    ----------
    model : Model
    rank_tol : float
        Relative tolerance of the numerical ranks.
    """

    def __init__(self, model: Model, rank_tol: float = 1e-8) -> None:
        self.n, self.m = model.n, model.m
        self.rank_tol = float(rank_tol)
        linear = isinstance(model, LinearModel)
        # fx = A and fu = B of a linear model never change: rank them once
        self._fx_ok: bool | None = None
        self._fu_rank: int | None = None
        if isinstance(model, LinearModel):
            self._fx_ok = numerical_rank(model.A, rank_tol) == self.n
            self._fu_rank = numerical_rank(model.B, rank_tol)
        self._fu_deficit = self.m - (self._fu_rank or 0)  # per step, linear models
        # diagonal features: Fu(i)ᵀ = [0 diag(u_i)], singular values |u_i|
        self._diag_u = linear and getattr(model, 'kind', '') == 'diagonal'
        self.start()

    def start(self) -> None:
        """A new cycle: forget the previous dimension and the rank history."""
        self._dim: int | None = None
        self._deficit = 0  # Σ_{h ≤ j < i} (m − rank fu(j)ᵀ)
        # condition (a): every fu(j)ᵀ so far of full rank m (constant for linear models)
        self._fu_full = self._fu_rank is None or self._fu_rank == self.m
        self._fx_all = True  # Assumption 1 along the cycle
        self.violations = 0
        self._start_pair: tuple[Array, Array] | None = None
        self._pair: tuple[Array, Array] | None = None

    @property
    def in_range(self) -> bool:
        """Check 0: the cycle's first and latest pairs within :data:`RANGE` (largest entry)."""
        for pair in (self._start_pair, self._pair):
            if pair is not None:
                v = pair[0].tolist() + pair[1].tolist()
                if not RANGE[0] <= max(*v, -min(v)) <= RANGE[1]:
                    return False
        return True

    def _Fu_full_at(self, u: Array, S: Array) -> bool:
        if self._diag_u:
            a = [abs(float(v)) for v in u.tolist()]
            return min(a) > self.rank_tol * max(a)
        return numerical_rank(S[:, self.n:], self.rank_tol) == self.m  # Fu(k)ᵀ

    def observe(self, dim: int, x: Array, u: Array, Mt: Array, S: Array) -> None:
        """After the dimension decision of step ``i`` (pair ``x_i, u_i``; blocks ``Mt``, ``S``).

        ``Mt = [fx(i)ᵀ Fx(i)ᵀ]`` and ``S = [fu(i)ᵀ Fu(i)ᵀ]`` (eqs. 7, 9).
        """
        prev = self._dim
        self._dim = dim
        if prev is None:  # the cycle's start: kept for the range check (check 0)
            self._start_pair = (x, u)
        self._pair = (x, u)
        if self._fu_rank is None:  # Jacobians that change along the trajectory
            self._observe_general(prev, dim, u, Mt, S)
            return
        # linear model: fx = A, fu = B constant; only Fu(i) (and the dimensions) change
        if prev is not None and prev > 1 and dim >= prev and self._fx_ok \
                and (self._fu_full or self._deficit < self.m) and self._Fu_full_at(u, S):
            self.violations += 1  # Theorem 1 promised dim Ω_{h:i} < dim Ω_{h:i-1}
        self._deficit += self._fu_deficit

    def _observe_general(self, prev: int | None, dim: int, u: Array, Mt: Array,
                         S: Array) -> None:
        self._fx_all = self._fx_all and numerical_rank(Mt[:, :self.n], self.rank_tol) == self.n
        if prev is not None and prev > 1 and dim >= prev and self._fx_all \
                and (self._fu_full or self._deficit < self.m) and self._Fu_full_at(u, S):
            self.violations += 1
        rank_fu = numerical_rank(S[:, :self.n], self.rank_tol)  # fu(i)ᵀ: S_i's first n cols
        self._deficit += self.m - rank_fu
        self._fu_full = self._fu_full and rank_fu == self.m


def error_bound(sv: Array, vt: Array, d: Array, v: Array, q: Array,
                normalization: Normalization, n: int) -> float:
    """First-order bound on ``‖δq̂‖ / ‖q̂‖`` for perturbations ``eps · ‖R‖`` of the constraints.

    ``sv``, ``vt``: SVD of the equilibrated constraints ``R D`` (``s = D y``); ``v``: the
    unit null vector ``s``; ``q``: its normalised q-part. The null vector ``y`` moves by
    ``Σ_j v_j (u_jᵀ δR y) / σ_j`` (j < N); each term is mapped to the weights through
    ``s = D y`` and the normalisation Jacobian (eq. 17).
    """
    if not (sv[:-1] > 0.0).all():
        return float('inf')
    scale = float(np.linalg.norm(vt[-1] * d))
    jac = normalization.jacobian(v[n:] * scale, q)
    moves = (vt[:-1] * d)[:, n:] @ jac.T  # (N-1, n_f): how q̂ follows each v_j
    terms = np.linalg.norm(moves, axis=1) * (sv[0] / sv[:-1])
    return float(EPS * np.linalg.norm(terms) / np.linalg.norm(q))
