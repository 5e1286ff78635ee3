r"""The bound under the PMP model: box segments, each segment's nuisance fit, :func:`crb_pmp`.

*Control box* (eq. 18): a step whose control is on a bound has no stationarity and, for
clipped-controller data, no costate equation across it. Every maximal run of interior,
consecutive steps (:mod:`sioc_core.active`) is its own PMP segment with its own nuisance
(first state, last costate); ``q`` is shared. The measurements of active steps carry no
information on ``q`` and are not used (nor is the dynamics across an active window: under
this model the unclipped components of an active control are not described).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from sioc_core.active import active_steps, interior_runs
from sioc_core.crb.bound import RANK_RTOL, CramerRaoBound, bound_from_blocks
from sioc_core.crb.chart import tangent_basis
from sioc_core.crb.tpbvp import PMPSolution, pmp_prediction
from sioc_core.errors import NotApplicableError, SiocError
from sioc_core.noise_model import stds

if TYPE_CHECKING:
    from numpy.typing import ArrayLike, NDArray

    from sioc_core.constraints import Box, Normalization
    from sioc_core.models import Model

    Array = NDArray[np.float64]

__all__ = ['Segment', 'check_data', 'crb_pmp', 'fit_nuisance', 'segments']

class Segment(NamedTuple):
    """Data of one PMP segment: measured pairs and the whitening."""

    start: int
    stop: int
    xs: Array
    us: Array
    wx: Array  # 1/σ_x (n,)
    wu: Array  # 1/σ_u (m,)


def _segment_residual(model: Model, q: Array, seg: Segment, nuis: Array,
                      guess: tuple[Array, Array] | None) -> tuple[Array, Array, Array,
                                                                 PMPSolution]:
    """Whitened residuals (pred − meas) of a segment and their Jacobians (q, nuisance)."""
    n = model.n
    L = seg.stop - seg.start
    sol = pmp_prediction(model, q, nuis[:n], nuis[n:], L,
                         guess=guess if guess is not None else (seg.xs, seg.us))
    r = np.concatenate((((sol.xs - seg.xs) * seg.wx).reshape(-1),
                        ((sol.us - seg.us) * seg.wu).reshape(-1)))
    dxs = np.zeros((L, n, 0)) if sol.dxs is None else sol.dxs
    dus = np.zeros((L, model.m, 0)) if sol.dus is None else sol.dus
    J = np.concatenate(((dxs * seg.wx[None, :, None]).reshape(L * n, -1),
                        (dus * seg.wu[None, :, None]).reshape(L * model.m, -1)))
    n_f = model.n_f
    return r, J[:, :n_f], J[:, n_f:], sol


def _initial_nuisance(model: Model, q: Array, seg: Segment) -> Array:
    """``x_start`` = the first measured state; ``λ_L`` from the last stationarity (min-norm)."""
    _fx, fu, _Fx, Fu = model.jacobians(seg.xs[-1], seg.us[-1])
    lam = np.linalg.lstsq(np.asarray(fu, dtype=float).T, -np.asarray(Fu, dtype=float).T @ q,
                          rcond=None)[0]
    return np.concatenate((seg.xs[0], lam))


def fit_nuisance(model: Model, q: Array, seg: Segment, nuis: Array | None,
                 max_iter: int = 30) -> tuple[Array, Array, Array, Array]:
    """Levenberg–Marquardt on one segment's nuisance (``q`` fixed).

    Returns the nuisance ``[x_start, λ_end]``, the whitened residuals and their Jacobians
    w.r.t. ``q`` and the nuisance. A linear model is linear in the nuisance: one step.
    """
    z = _initial_nuisance(model, q, seg) if nuis is None else np.array(nuis, dtype=float)
    r, J_q, J_n, sol = _segment_residual(model, q, seg, z, None)
    cost = float(r @ r)
    mu = 0.0
    for _ in range(max_iter):
        if cost == 0.0:
            break
        d = np.sqrt(np.einsum('ij,ij->j', J_n, J_n))
        d = np.where(d > 0.0, d, 1.0)
        U, s, vt = np.linalg.svd(J_n / d, full_matrices=False)
        keep = s > RANK_RTOL * (s[0] if s.size else 0.0)  # rank-deficient nuisance
        s_k = s[keep]
        step = (vt[keep].T @ (s_k / (s_k ** 2 + mu) * (U[:, keep].T @ -r))) / d
        try:
            r_t, Jq_t, Jn_t, sol_t = _segment_residual(model, q, seg, z + step,
                                                       (sol.xs, sol.us))
            cost_t = float(r_t @ r_t)
        except NotApplicableError:
            cost_t = math.inf
        if cost_t <= cost:
            small = cost - cost_t <= 1e-14 * cost or float(
                np.linalg.norm(step * d)) <= 1e-13 * (1.0 + float(np.linalg.norm(z * d)))
            z, r, J_q, J_n, sol, cost = z + step, r_t, Jq_t, Jn_t, sol_t, cost_t
            mu = mu / 10.0
            if small:
                break
        else:
            mu = max(10.0 * mu, 1e-6 * float(s[0] ** 2) if s.size else 1.0)
            if mu > 1e20 * max(float(s[0] ** 2) if s.size else 1.0, 1e-300):
                break
    return z, r, J_q, J_n


def segments(xs: Array, us: Array, sigma_x: Array, sigma_u: Array, box: Box | None,
             steps: ArrayLike | None, active: ArrayLike | None) -> list[Segment]:
    """The interior runs of the pairs (``active`` overrides the box's tolerance), whitened."""
    interior = ~(active_steps(us, box) if active is None else np.asarray(active, dtype=bool))
    wx, wu = 1.0 / sigma_x, 1.0 / sigma_u
    return [Segment(a, b, xs[a:b], us[a:b], wx, wu)
            for a, b in interior_runs(xs.shape[0], interior, steps)]


def check_data(model: Model, xs: ArrayLike, us: ArrayLike, sigma_x: ArrayLike,
               sigma_u: ArrayLike) -> tuple[Array, Array, Array, Array]:
    """``(xs, us, σ_x, σ_u)`` as arrays: (K, n), (K, m) finite pairs and the stds (n,), (m,)."""
    xa = np.asarray(xs, dtype=float)
    ua = np.asarray(us, dtype=float)
    if xa.ndim != 2 or ua.ndim != 2 or xa.shape[0] != ua.shape[0] or xa.shape[1] != model.n \
            or ua.shape[1] != model.m:
        msg = (f'xs and us must be (K, {model.n}) and (K, {model.m}); got {xa.shape} '
               f'and {ua.shape}')
        raise SiocError(msg)
    if not (np.all(np.isfinite(xa)) and np.all(np.isfinite(ua))):
        msg = 'xs and us must be finite'
        raise SiocError(msg)
    return (xa, ua, stds('sigma_x', sigma_x, model.n),
            stds('sigma_u', sigma_u, model.m))


def crb_pmp(model: Model, q: ArrayLike, xs: ArrayLike, us: ArrayLike, sigma_x: ArrayLike,
            sigma_u: ArrayLike, normalization: Normalization, box: Box | None = None,
            steps: ArrayLike | None = None, active: ArrayLike | None = None) -> CramerRaoBound:
    """Cramér–Rao bound on ``q`` under the PMP model (any horizon, any terminal cost).

    The bound is evaluated at ``q`` and at the nuisance (each segment's first state and
    last costate) that fits the given pairs best for this ``q`` (Gauss–Newton; on pairs
    that are optimal for ``q`` this reproduces them exactly).

    Parameters
    ----------
    model : Model
    q : array_like (n_f,)
        Weights at which to evaluate the bound (the truth, or a fit).
    xs, us : array_like (K, n), (K, m)
        The pairs (clean, or the measured ones).
    sigma_x, sigma_u : array_like (n,), (m,) or scalar
        Absolute noise stds.
    normalization : Normalization
        Fixes the scale of ``q`` (eq. 17).
    box : Box, optional
        Steps whose control is on a bound split the data into segments (eq. 18).
    steps : array_like of int (K,), optional
        Step labels; a missing step splits the data too.
    active : array_like of bool (K,), optional
        Override the active steps (default ``not box.interior(u_k)``; for noisy data see
        :func:`active_steps`).

    Returns
    -------
    CramerRaoBound

    Raises
    ------
    NotApplicableError
        No interior pair, or the PMP conditions are singular at ``q``.
    """
    qa = np.asarray(q, dtype=float)
    xa, ua, sx, su = check_data(model, xs, us, sigma_x, sigma_u)
    segs = segments(xa, ua, sx, su, box, steps, active)
    if not segs:
        msg = 'no interior pair: the PMP model has no stationarity to use'
        raise NotApplicableError(msg)
    T = tangent_basis(normalization, qa)
    blocks = []
    nuisance = []
    for seg in segs:
        z, _r, J_q, J_n = fit_nuisance(model, qa, seg, None)
        blocks.append((J_q @ T, J_n))
        nuisance.append(z)
    return bound_from_blocks('pmp', qa, model.labels, T, blocks,
                             [(s.start, s.stop) for s in segs], nuisance)
