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
by ``test/core/test_sioc_properties.py``): on noiseless data a certified estimate is within
``tolerance`` (relative) of the weights that generated the data.

Cost: for :class:`~sioc_core.models.LinearModel` the Jacobians ``fx = A`` and ``fu = B``
are constant and checked once; with diagonal features ``Fu(i)ᵀ = [0 diag(u_i)]``, whose
rank is read off ``u_i``. A :class:`~sioc_core.robots.URDFModel` has the same ``Fu(i)ᵀ``
(``[0 diag(τ_i) 0]``), and its ``fx`` and ``fu`` have full numerical rank whenever the
cheap upper bounds of :meth:`~sioc_core.robots.URDFModel.condition_bounds` on their
condition numbers are below ``SHORTCUT_MARGIN / rank_tol``; the SVD is then skipped
(its decision would be the same: ``σ_min/σ_max ≥ rank_tol / SHORTCUT_MARGIN`` leaves
room for every rounding error), and done otherwise. Other models pay one small SVD per
Jacobian and step.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from types import MappingProxyType
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from sioc_core.checks import (
    DynamicsCheck,
    feasibility,
    mismatch,
)
from sioc_core.linalg import EPS
from sioc_core.models import LinearModel
from sioc_core.robots import URDFModel

if TYPE_CHECKING:
    from collections.abc import Callable, Mapping

    from numpy.typing import NDArray

    from sioc_core.constraints import Normalization
    from sioc_core.models import Model

    Array = NDArray[np.float64]

__all__ = ['CHECKS', 'RANGE', 'CertificateRule', 'DynamicsCheck', 'Evidence', 'Theorem1Monitor',
           'Verdict', 'error_bound', 'feasibility', 'mismatch', 'numerical_rank']

#: A condition-number bound below ``SHORTCUT_MARGIN / rank_tol`` proves full numerical
#: rank (URDF models' ``fx`` and ``fu``) without an SVD.
SHORTCUT_MARGIN = 1e-2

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


#: Every check of the certificate, in the order :meth:`CertificateRule.verdict` applies
#: them; each record names all of them (``Estimate.checks``).
CHECKS = ('numerics', 'range', 'dynamics', 'redundancy', 'agreement', 'rank', 'consistency',
          'Theorem 1', 'feasibility', 'conditioning')

#: Rounding level of the residual ``σ_N/‖R̃‖_F`` of exactly consistent float64 rows, in
#: units of eps; above it the residual is read as the data's precision (check 8).
RESIDUAL_EPS = 1.5


class Verdict(NamedTuple):
    """Outcome of the certificate.

    ``certified``; ``reason``: ``'certified'`` or the first failed check with its numbers;
    ``checks``: every check of :data:`CHECKS` → passed.
    """

    certified: bool
    reason: str
    checks: Mapping[str, bool] = MappingProxyType({})


class Evidence(NamedTuple):
    """What an identification offers the certificate, besides gap, residual and bound.

    Attributes
    ----------
    off_dynamics : int
        Pairs off the dynamics among the estimator's recent pairs (:class:`DynamicsCheck`).
    pairs : int
        Recent pairs the count is over.
    spare : int or None
        Rows beyond the ``N − 1`` an identification needs (``None``: not counted).
    infeasible : str or None
        Why the weights make the cost indefinite (:func:`feasibility`), ``None`` if not.
    precision : float
        Relative precision of the cycle's data: declared, or estimated from the spare
        rows' residual and from the spread to the sequence's previous estimate; the
        error bound is scaled by ``precision / eps`` (check 9).
    compared : bool
        A previous estimate of the same sequence was there to compare with (check 4).
    estimated : bool
        ``precision`` was raised above the declared one by the data themselves.
    """

    off_dynamics: int = 0
    pairs: int = 0
    spare: int | None = None
    infeasible: str | None = None
    precision: float = EPS
    compared: bool = False
    estimated: bool = False


@dataclass(frozen=True)
class CertificateRule:
    """The documented certificate rule (module docstring); its numbers.

    Parameters
    ----------
    tolerance : float
        Relative error a certified estimate is promised not to exceed.
    safety : float
        ``error_bound`` must be below ``tolerance / safety``.
    residual_factor : float
        ``residual`` must be below ``residual_factor · floor`` (the estimator's floor).
    rank_tol : float
        Relative tolerance of the numerical ranks of Theorem 1's matrices.
    data_precision : float
        Relative precision of the observed pairs, at least machine epsilon (noiseless
        data); ``error_bound`` is scaled by ``data_precision / eps`` (check 8).
    spare_min : int
        Spare rows (beyond ``N − 1``) a certificate needs (check 3).
    estimated_safety : float
        The safety factor when the precision was read off the data (the residual of
        the spare rows, the agreement spread): such an estimate is good to an order of
        magnitude (measured on UR5 FDDP data at ``th_stop`` 1e-9: errors up to 12 × the
        bound scaled by it).
    """

    tolerance: float = 1e-6
    safety: float = 2.0
    residual_factor: float = 1e3
    rank_tol: float = 1e-8
    data_precision: float = EPS
    spare_min: int = 1
    estimated_safety: float = 20.0

    def verdict(self, gap: float | None, residual: float | None, bound: float | None,
                gap_min: float, floor: float, theorem1_violations: int,
                method: str = 'rows', in_range: bool = True,
                evidence: Evidence | None = None) -> Verdict:
        """Apply every check of :data:`CHECKS`; the reason names the first that failed.

        Every method is judged by this one rule: a method that cannot supply what a check
        needs (the row form's error bound and Theorem 1 monitor) fails that check, and
        the verdict says so. ``bound`` is the error bound already scaled to the data's
        precision (:meth:`scaled_bound`).
        """
        ev = Evidence() if evidence is None else evidence
        limit = self.residual_factor * floor
        passed = (method == 'rows' and bound is not None, in_range,
                  not mismatch(ev.off_dynamics, ev.pairs),
                  ev.spare is not None and ev.spare >= self.spare_min, ev.compared,
                  gap is not None and gap >= gap_min,
                  residual is not None and residual <= limit, not theorem1_violations,
                  ev.infeasible is None,
                  bound is not None and bound * self.safety_for(ev) <= self.tolerance)
        checks = MappingProxyType(dict(zip(CHECKS, passed, strict=True)))
        if all(passed):
            return Verdict(True, 'certified', checks)
        why: dict[str, Callable[[], str]] = {  # only the first failed message is formatted
            'numerics': lambda: f'{method!r} has no valid error bound (only the row form '
                                'supplies the bound and the Theorem 1 monitor)',
            'range': lambda: f'pair magnitudes outside [{RANGE[0]:g}, {RANGE[1]:g}]',
            'dynamics': lambda: f'{ev.off_dynamics} of {ev.pairs} pairs off the dynamics (the '
                                'model does not match the data: dt, URDF, integrator?)',
            'redundancy': lambda: f'{ev.spare} spare rows < {self.spare_min} (nothing left '
                                  'to check the data against the model)',
            'agreement': lambda: 'no earlier estimate of this sequence to compare with',
            'rank': lambda: f'gap {gap} < gap_min {gap_min:g}',
            'consistency': lambda: f'residual {residual} > {limit:.1e}',
            'Theorem 1': lambda: f'{theorem1_violations} step(s) of the cycle did not '
                                 'shrink the intersection',
            'feasibility': lambda: str(ev.infeasible),
            'conditioning': lambda: f'error bound {bound} > '
                                    f'{self.tolerance / self.safety_for(ev):.1e}',
        }
        name = next(n for n, ok in zip(CHECKS, passed, strict=True) if not ok)
        return Verdict(False, f'{name}: {why[name]()}', checks)

    def safety_for(self, evidence: Evidence) -> float:
        """``safety``, or ``estimated_safety`` when the precision was read off the data."""
        return self.estimated_safety if evidence.estimated else self.safety

    def precision(self, residual: float | None, spare: int | None,
                  declared: float = EPS) -> float:
        """Relative precision of a cycle: declared, or read off its spare rows' residual.

        Exactly consistent float64 rows leave ``residual ≈ eps``; a larger residual of
        spare rows is the data's own inconsistency (solver tolerance, noise), and the
        error bound grows with it (first order). Without spare rows nothing is read.
        """
        out = max(self.data_precision, declared, EPS)
        if residual is not None and spare and residual > RESIDUAL_EPS * EPS:
            out = max(out, residual / RESIDUAL_EPS)
        return out

    def scaled_bound(self, bound: float, precision: float) -> float:
        """The eps-level error bound at the data's relative ``precision`` (first order)."""
        return bound * max(1.0, precision / EPS)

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
        # diagonal features: Fu(i)ᵀ = [0 diag(u_i)], singular values |u_i| (also URDF models)
        self._urdf = model if isinstance(model, URDFModel) else None
        self._diag_u = (linear and getattr(model, 'kind', '') == 'diagonal') \
            or self._urdf is not None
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
            self._observe_general(prev, dim, x, u, Mt, S)
            return
        # linear model: fx = A, fu = B constant; only Fu(i) (and the dimensions) change
        if prev is not None and prev > 1 and dim >= prev and self._fx_ok \
                and (self._fu_full or self._deficit < self.m) and self._Fu_full_at(u, S):
            self.violations += 1  # Theorem 1 promised dim Ω_{h:i} < dim Ω_{h:i-1}
        self._deficit += self._fu_deficit

    def _observe_general(self, prev: int | None, dim: int, x: Array, u: Array, Mt: Array,
                         S: Array) -> None:
        fx_full, fu_full = False, False  # proven full rank without an SVD (URDF models)
        if self._urdf is not None:
            limit = SHORTCUT_MARGIN / self.rank_tol
            cond_fx, cond_fu = self._urdf.condition_bounds(x, Mt, S)
            fx_full, fu_full = cond_fx < limit, cond_fu < limit
        self._fx_all = self._fx_all and (
            fx_full or numerical_rank(Mt[:, :self.n], self.rank_tol) == self.n)
        if prev is not None and prev > 1 and dim >= prev and self._fx_all \
                and (self._fu_full or self._deficit < self.m) and self._Fu_full_at(u, S):
            self.violations += 1
        # fu(i)ᵀ: S_i's first n columns
        rank_fu = self.m if fu_full else numerical_rank(S[:, :self.n], self.rank_tol)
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
