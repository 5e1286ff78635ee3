"""Pool the weights of many recordings: one precision-weighted estimate and a χ² test.

Each recording ``i`` brings an estimate ``q̂_i`` and its covariance ``C_i`` (the ``noisy``
estimator's). The scale of ``q`` is fixed by the problem's normalisation, so ``C_i`` is
singular: a known element has variance 0, a known norm leaves the radial direction
without variance. Everything is therefore done in the *free coordinates*
``z = Uᵀ(q − c)``, with ``U`` an orthonormal basis (``n_f × r``) of the directions the
normalisation leaves free and ``c`` a point of the normalisation's set:

- known element ``q[i] = v``: ``U`` = the other unit vectors, ``c = v e_i``, ``r = n_f − 1``;
- known norm ``‖q‖ = ρ``: ``U`` spans the plane orthogonal to the mean direction of the
  estimates, ``c`` = that direction times ``ρ`` (the tangent plane; the pooled ``q`` is
  projected back onto the sphere), ``r = n_f − 1``.

With ``S_i = Uᵀ C_i U`` and ``P_i = S_i⁻¹``:

- pooled estimate ``z̄ = (Σ P_i)⁻¹ Σ P_i z_i``, covariance ``(Σ P_i)⁻¹``;
- homogeneity ("one cost for all"): ``T = Σ (z_i − z̄)ᵀ P_i (z_i − z̄)`` is ``χ²`` with
  ``(K − 1) r`` degrees of freedom when the ``K`` recordings share one ``q`` and their
  covariances are right; rejected at ``level`` when its p-value is below ``level``;
- which recordings differ: the Mahalanobis distance of each from the pool of the
  *others* (leave one out, so an odd recording does not hide by pulling the pool),
  ``d_i² = e_iᵀ (S_i + (Σ_{j≠i} P_j)⁻¹)⁻¹ e_i`` with ``e_i = z_i − z̄_{−i}``, ``χ²`` with
  ``r`` degrees of freedom; recording ``i`` differs when its p-value is below
  ``level / K`` (Bonferroni: at most ``level`` chance of flagging any recording of a
  homogeneous fleet).

numpy and scipy only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy import stats

if TYPE_CHECKING:
    from collections.abc import Sequence

    from numpy.typing import NDArray

    from sioc_core.constraints import Normalization

    Array = NDArray[np.float64]

__all__ = ['DEFAULT_LEVEL', 'Pooled', 'free_basis', 'pool']

#: Default significance level of the homogeneity test and of the per-recording flags.
DEFAULT_LEVEL = 0.01
#: An eigenvalue of ``S_i`` at most this times its largest makes ``S_i`` singular.
SINGULAR = 1e-12


@dataclass(frozen=True)
class Pooled:
    """The pooled estimate of a fleet and its tests (:func:`pool`).

    Attributes
    ----------
    weights, covariance : ndarray (n_f,), (n_f, n_f)
        Pooled ``q`` and its covariance (``U S̄ Uᵀ``: 0 along the normalisation).
    std : ndarray (n_f,)
        Square roots of the covariance's diagonal.
    used : ndarray of bool (N,)
        The recordings that entered the pool; ``notes[i]`` says why another did not.
    notes : list of str
        Per recording: ``''`` when used, else the reason.
    statistic, dof, p_value : float, int, float
        The homogeneity test: ``T``, ``(K − 1) r``, ``P(χ² ≥ T)``.
    level : float
        Significance level of the test and of the flags.
    homogeneous : bool
        ``p_value ≥ level``: the data do not reject one cost for all.
    distance, distance_p : ndarray (N,)
        Per recording the leave-one-out Mahalanobis distance ``d_i`` (NaN when not used)
        and ``P(χ²_r ≥ d_i²)``.
    differs : ndarray of bool (N,)
        ``distance_p < level / K``.
    threshold : float
        The distance above which a recording differs.
    free : int
        ``r``, the free coordinates.
    """

    weights: Array
    covariance: Array
    std: Array
    used: NDArray[np.bool_]
    notes: list[str]
    statistic: float
    dof: int
    p_value: float
    level: float
    homogeneous: bool
    distance: Array
    distance_p: Array
    differs: NDArray[np.bool_]
    threshold: float
    free: int


def free_basis(normalization: Normalization, weights: Array) -> tuple[Array, Array]:
    """``U`` (n_f, r) and the centre ``c`` (n_f,) of the free coordinates ``z = Uᵀ(q − c)``.

    ``weights`` (K, n_f) are the estimates: a known norm takes its tangent plane at their
    mean direction.
    """
    n_f = weights.shape[1]
    if normalization.index is not None:
        keep = [j for j in range(n_f) if j != normalization.index]
        centre = np.zeros(n_f)
        centre[normalization.index] = normalization.value
        return np.eye(n_f)[:, keep], centre
    units = weights / np.linalg.norm(weights, axis=1, keepdims=True)
    mean = units.mean(axis=0)
    direction = mean / np.linalg.norm(mean)
    _, _, vt = np.linalg.svd(direction[None, :])
    return vt[1:].T.copy(), direction * float(normalization.norm or 1.0)


def _precision(cov: Array, basis: Array) -> Array | None:
    """``(Uᵀ C U)⁻¹``, or ``None`` when it is singular or not positive definite."""
    s = basis.T @ cov @ basis
    s = 0.5 * (s + s.T)
    w = np.linalg.eigvalsh(s)
    if not np.all(np.isfinite(w)) or w.min() <= SINGULAR * max(float(w.max()), 0.0):
        return None
    inv: Array = np.linalg.inv(s).astype(np.float64, copy=False)
    return inv


def _check(weights: Array | None, cov: Array | None, n_f: int) -> str:
    if weights is None:
        return 'no estimate'
    if cov is None:
        return 'no covariance (the method gives none)'
    if weights.shape != (n_f,) or cov.shape != (n_f, n_f):
        return f'shapes {weights.shape}, {cov.shape} for n_f = {n_f}'
    if not (np.all(np.isfinite(weights)) and np.all(np.isfinite(cov))):
        return 'non-finite estimate or covariance'
    return ''


def pool(weights: Sequence[Array | None], covariances: Sequence[Array | None],
         normalization: Normalization, level: float = DEFAULT_LEVEL) -> Pooled:
    """Pool the recordings' estimates (see the module docstring for the formulas).

    Parameters
    ----------
    weights : sequence of ndarray (n_f,) or None
        Each recording's final estimate (``None``: none).
    covariances : sequence of ndarray (n_f, n_f) or None
        Their covariances (``None``: the method gives none).
    normalization : Normalization
        How the scale of ``q`` is fixed (the free coordinates follow from it).
    level : float
        Significance level, in (0, 1).

    Raises
    ------
    ValueError
        Fewer than two recordings with a usable covariance (the message says why each of
        the others could not be used), or a bad ``level``.
    """
    if not 0.0 < level < 1.0:
        msg = f'level must be in (0, 1), got {level}'
        raise ValueError(msg)
    count = len(weights)
    sizes = [np.asarray(w).shape[0] for w in weights if w is not None]
    n_f = max(set(sizes), key=sizes.count) if sizes else 0
    qs = [None if w is None else np.asarray(w, dtype=float) for w in weights]
    cs = [None if c is None else np.asarray(c, dtype=float) for c in covariances]
    notes = [_check(q, c, n_f) for q, c in zip(qs, cs, strict=True)]
    ok = [i for i in range(count) if not notes[i]]
    if len(ok) < 2:
        reasons = sorted({n for n in notes if n})
        msg = (f'cannot pool: {len(ok)} of {count} recordings have an estimate with a '
               f"covariance ({'; '.join(reasons) or 'no recording'})")
        raise ValueError(msg)
    stacked = np.array([qs[i] for i in ok])
    basis, centre = free_basis(normalization, stacked)
    precisions: dict[int, Array] = {}
    for i in ok:
        p = _precision(cs[i], basis)  # type: ignore[arg-type]
        if p is None:
            notes[i] = 'covariance singular in the free coordinates'
        else:
            precisions[i] = p
    used_idx = sorted(precisions)
    if len(used_idx) < 2:
        msg = (f'cannot pool: {len(used_idx)} of {count} recordings have a covariance that '
               'is positive definite in the free coordinates')
        raise ValueError(msg)
    return _pooled(qs, notes, precisions, basis, centre, normalization, level)


def _fit(z: dict[int, Array], precisions: dict[int, Array],
         members: list[int]) -> tuple[Array, Array, Array]:
    """Total precision, information ``Σ P_i z_i`` and ``z̄`` of ``members``."""
    total: Array = np.sum([precisions[i] for i in members], axis=0)
    info: Array = np.sum([precisions[i] @ z[i] for i in members], axis=0)
    z_bar: Array = np.linalg.solve(total, info).astype(np.float64, copy=False)
    return total, info, z_bar


def _distances(z: dict[int, Array], precisions: dict[int, Array],
               members: list[int]) -> dict[int, float]:
    """``d_i²`` of every recording from the pool of the members other than itself."""
    total, info, z_bar = _fit(z, precisions, members)
    inside = set(members)
    d2 = {}
    for i, zi in z.items():
        if i in inside:
            rest = total - precisions[i]
            e = zi - np.linalg.solve(rest, info - precisions[i] @ zi)
            v = np.linalg.inv(precisions[i]) + np.linalg.inv(rest)
        else:
            e = zi - z_bar
            v = np.linalg.inv(precisions[i]) + np.linalg.inv(total)
        d2[i] = max(float(e @ np.linalg.solve(v, e)), 0.0)
    return d2


def _members(z: dict[int, Array], precisions: dict[int, Array],
             limit: float) -> tuple[list[int], dict[int, float]]:
    """The recordings that agree: drop the farthest while it differs, readmit the others.

    A recording of another robot would pull the pool (its small-variance directions are
    not the fleet's) and hide, or make the others look odd; so the pool is refitted
    without the farthest recording while its leave-one-out ``d²`` exceeds ``limit``, and
    a dropped recording within ``limit`` of the final pool is taken back.
    """
    members = sorted(z)
    for _ in range(2 * len(z) + 2):
        d2 = _distances(z, precisions, members)
        worst = max(members, key=lambda i: d2[i])
        if d2[worst] > limit and len(members) > 2:
            members.remove(worst)
            continue
        back = [i for i in z if i not in members and d2[i] <= limit]
        if not back:
            return members, d2
        members = sorted(members + back)
    return members, _distances(z, precisions, members)


def _pooled(qs: list[Array | None], notes: list[str], precisions: dict[int, Array],
            basis: Array, centre: Array, normalization: Normalization,
            level: float) -> Pooled:
    count, r = len(qs), basis.shape[1]
    idx = sorted(precisions)
    k = len(idx)
    z = {i: basis.T @ (qs[i] - centre) for i in idx}  # type: ignore[operator]
    _, _, z_all = _fit(z, precisions, idx)
    statistic = float(sum((z[i] - z_all) @ precisions[i] @ (z[i] - z_all) for i in idx))
    dof = (k - 1) * r
    p_value = float(stats.chi2.sf(statistic, dof))
    limit = float(stats.chi2.isf(level / k, r))
    members, d2 = _members(z, precisions, limit)
    total, _, z_bar = _fit(z, precisions, members)
    distance = np.full(count, np.nan)
    distance_p = np.full(count, np.nan)
    for i in idx:
        distance[i] = np.sqrt(d2[i])
        distance_p[i] = float(stats.chi2.sf(d2[i], r))
    differs = np.zeros(count, dtype=bool)
    differs[idx] = distance_p[idx] < level / k
    for i in idx:
        if i not in members:
            notes[i] = 'left out: differs from the others'
    s_bar = np.linalg.inv(total)
    q_bar = centre + basis @ z_bar
    if normalization.norm is not None:
        q_bar *= float(normalization.norm) / float(np.linalg.norm(q_bar))
    cov = basis @ s_bar @ basis.T
    used = np.zeros(count, dtype=bool)
    used[members] = True
    return Pooled(q_bar, cov, np.sqrt(np.clip(np.diag(cov), 0.0, None)), used, notes,
                  statistic, dof, p_value, level, p_value >= level, distance, distance_p,
                  differs, float(np.sqrt(limit)), r)
