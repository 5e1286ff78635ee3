r"""The Cramér–Rao bound itself: from whitened Jacobian blocks to ``C_q`` and its summaries.

Each run contributes the whitened Jacobian of its predictions w.r.t. the free weights
``J_a`` and its nuisance ``J_n``; the nuisance is projected out (the efficient
information ``J_aᵀ(I − P_n)J_a``), the stacked rows give ``C_a = F_a⁻¹`` and
``C_q = T C_a Tᵀ`` (:class:`CramerRaoBound`). An efficient estimator's error is
``e ~ N(0, C_q)`` (:func:`efficient_error`); :func:`relative_noise` is the convention
"σ times the per-coordinate std of the clean trajectory".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np

from sioc_core.errors import SiocError

if TYPE_CHECKING:
    from collections.abc import Sequence

    from numpy.typing import ArrayLike, NDArray

    Array = NDArray[np.float64]

__all__ = ['RANK_RTOL', 'CramerRaoBound', 'ModelName', 'bound_from_blocks', 'efficient_error',
           'range_basis', 'relative_noise']

ModelName = Literal['pmp', 'lqr']


#: Relative singular value below which a direction carries no information.
RANK_RTOL = 1e-10


def relative_noise(xs: ArrayLike, us: ArrayLike, sigma: float) -> tuple[Array, Array]:
    """Absolute stds ``σ · std_k(x_k)`` and ``σ · std_k(u_k)``, per coordinate.

    Parameters
    ----------
    xs : array_like (K_x, n)
        Clean states (the benchmarks pass the ``K + 1`` states of a ``K``-pair run).
    us : array_like (K, m)
        Clean controls.
    sigma : float
        Relative noise level (> 0).

    Returns
    -------
    sigma_x : ndarray (n,)
    sigma_u : ndarray (m,)

    Raises
    ------
    SiocError
        When ``sigma`` is not positive or a coordinate does not vary (its relative
        noise would be zero).
    """
    if not (sigma > 0.0 and math.isfinite(sigma)):
        msg = f'relative noise level must be positive and finite, got {sigma!r}'
        raise SiocError(msg)
    out = []
    for name, arr in (('x', np.asarray(xs, dtype=float)), ('u', np.asarray(us, dtype=float))):
        std = arr.std(axis=0)
        flat = np.flatnonzero(~(std > 0.0))
        if flat.size:
            msg = (f'{name}{flat[0] + 1} does not vary over the trajectory: a relative noise '
                   'level is undefined for it (give absolute stds)')
            raise SiocError(msg)
        out.append(sigma * std)
    return out[0], out[1]


def efficient_error(covariance: ArrayLike, q: ArrayLike, quantiles: Sequence[float] = (0.5, 0.9),
                    samples: int = 200_000, seed: int = 0) -> Array:
    """Quantiles of ``‖e‖/‖q‖`` for an efficient estimator, ``e ~ N(0, C_q)``.

    Parameters
    ----------
    covariance : array_like (n_f, n_f)
        ``C_q`` (positive semi-definite; e.g. :attr:`CramerRaoBound.covariance`).
    q : array_like (n_f,)
    quantiles : sequence of float
        In [0, 1]; default median and p90.
    samples : int
        Monte-Carlo draws (200 000 give the quantiles to about 0.3 %).
    seed : int
        Of ``numpy.random.default_rng``.

    Returns
    -------
    ndarray (len(quantiles),)
        ``inf`` when the covariance has an infinite entry (a direction the data do not
        determine).
    """
    C = np.asarray(covariance, dtype=float)
    qa = np.asarray(q, dtype=float)
    if not np.all(np.isfinite(C)):
        return np.full(len(quantiles), np.inf)
    w, V = np.linalg.eigh(0.5 * (C + C.T))
    root = V * np.sqrt(np.clip(w, 0.0, None))
    z = np.random.default_rng(seed).standard_normal((samples, C.shape[0]))
    rel = np.linalg.norm(z @ root.T, axis=1) / float(np.linalg.norm(qa))
    return np.asarray(np.quantile(rel, list(quantiles)), dtype=float)


@dataclass(frozen=True)
class CramerRaoBound:
    """The Cramér–Rao bound on ``q`` under one prediction model.

    Attributes
    ----------
    model : {'pmp', 'lqr'}
        The prediction model.
    q : ndarray (n_f,)
        Weights at which the bound is evaluated.
    labels : list of str
        Feature names.
    covariance : ndarray (n_f, n_f)
        ``C_q``, the bound on the covariance of an unbiased ``q̂`` (zero row and column
        for a known element). Restricted to the directions the data determine; see
        ``unidentified``.
    std : ndarray (n_f,)
        ``sqrt(diag C_q)``; 0 for the known element, ``inf`` for a weight with a
        component along an unidentified direction.
    rms : float
        Relative rms error ``sqrt(tr C_q)/‖q‖`` (``inf`` if anything is unidentified).
    directions : ndarray (n_f, r)
        Unit eigenvectors of ``C_q`` (in ``q`` coordinates), largest variance first.
    direction_std : ndarray (r,)
        Std of ``q̂`` along each direction (``inf`` for unidentified ones, listed first).
    unidentified : ndarray (n_f, d)
        Free directions with no information at all (``d = 0`` normally).
    fisher : ndarray (n_f - 1, n_f - 1)
        Efficient Fisher information of the free coordinates ``a`` (``q = q₀ + T a``).
    basis : ndarray (n_f, n_f - 1)
        ``T``, the free directions (:func:`tangent_basis`).
    segments : list of (int, int)
        PMP: the runs ``[start, stop)`` of pairs used; LQR: the runs with their own ``x_0``.
    measurements : int
        Number of scalar measurements that entered.
    nuisance : list of ndarray
        The nuisance at which the bound is evaluated, per segment: PMP
        ``[x_start, λ_end]`` (2n,) fitted to the pairs for this ``q``; LQR ``x_0`` (n,).
    """

    model: ModelName
    q: Array
    labels: list[str]
    covariance: Array
    std: Array
    rms: float
    directions: Array
    direction_std: Array
    unidentified: Array
    fisher: Array
    basis: Array
    segments: list[tuple[int, int]] = field(default_factory=list)
    measurements: int = 0
    nuisance: list[Array] = field(default_factory=list)

    @property
    def rel_std(self) -> Array:
        """``std / |q|`` per weight (``inf`` where ``q_i = 0`` and std > 0)."""
        with np.errstate(divide='ignore', invalid='ignore'):
            out = np.where(self.std == 0.0, 0.0, self.std / np.abs(self.q))
        return np.asarray(out, dtype=float)

    def efficient_error(self, quantiles: Sequence[float] = (0.5, 0.9),
                        samples: int = 200_000, seed: int = 0) -> Array:
        """Quantiles of an efficient estimator's ``‖e‖/‖q‖`` (:func:`efficient_error`)."""
        if self.unidentified.shape[1]:
            return np.full(len(quantiles), np.inf)
        return efficient_error(self.covariance, self.q, quantiles, samples, seed)

    def data_factor(self, target: float) -> Array:
        """How many times more data of the same kind bring each rel. std to ``target``.

        The information adds up over independent pairs, so the std falls as
        ``1/sqrt(amount)``: the factor is ``(rel_std / target)²`` (≤ 1: already there).
        """
        return np.asarray((self.rel_std / float(target)) ** 2, dtype=float)

    def dominant(self, direction: int, count: int = 2) -> list[tuple[str, float]]:
        """The ``count`` weights with the largest share of a direction, with the share."""
        vec = self.directions[:, direction]
        order = np.argsort(-np.abs(vec))[:count]
        return [(self.labels[i], float(vec[i])) for i in order]


def bound_from_blocks(model_name: ModelName, q: Array, labels: list[str], basis: Array,
                      blocks: list[tuple[Array, Array]], segments: list[tuple[int, int]],
                      nuisance: list[Array]) -> CramerRaoBound:
    """The bound from whitened Jacobian blocks ``(J_a, J_n)`` (free weights, nuisance) per run.

    Each run's nuisance columns are projected out of its ``J_a`` (efficient information);
    the projected rows are stacked and their SVD (columns equilibrated) gives
    ``C_a = F_a⁻¹``, with directions below :data:`RANK_RTOL` as unidentified.
    """
    n_a = basis.shape[1]
    rows = []
    count = 0
    for J_a, J_n in blocks:
        count += J_a.shape[0]
        U = range_basis(J_n)
        rows.append(J_a - U @ (U.T @ J_a))
    J = np.vstack(rows) if rows else np.zeros((0, n_a))
    if J.shape[0] < n_a:  # fewer measurements than unknowns: pad, so V is complete
        J = np.vstack((J, np.zeros((n_a - J.shape[0], n_a))))
    scale = np.sqrt(np.einsum('ij,ij->j', J, J))
    scale = np.where(scale > 0.0, scale, 1.0)
    _u, s_full, vt = np.linalg.svd(J / scale, full_matrices=False)
    keep = s_full > RANK_RTOL * (s_full[0] if n_a else 0.0)
    V = vt.T
    fisher = J.T @ J
    Vk = V[:, keep] / scale[:, None]  # C_a = D V S⁻² Vᵀ D over the identified part
    C_a = (Vk / s_full[keep] ** 2) @ Vk.T
    C_q = basis @ C_a @ basis.T
    C_q = 0.5 * (C_q + C_q.T)
    # unidentified directions, in q coordinates (orthonormalised)
    null = (basis @ (V[:, ~keep] / scale[:, None]) if np.any(~keep)
            else np.zeros((q.shape[0], 0)))
    if null.shape[1]:
        null = np.linalg.qr(null)[0]
    std = np.sqrt(np.clip(np.diag(C_q), 0.0, None))
    if null.shape[1]:
        std = np.where(np.any(np.abs(null) > 1e-8, axis=1), np.inf, std)
    w, E = np.linalg.eigh(C_q)
    order = np.argsort(-w)[:n_a - null.shape[1]]
    directions = np.hstack((null, E[:, order]))
    direction_std = np.concatenate((np.full(null.shape[1], np.inf),
                                    np.sqrt(np.clip(w[order], 0.0, None))))
    rms = (math.inf if null.shape[1] else
           float(np.sqrt(max(np.trace(C_q), 0.0)) / np.linalg.norm(q)))
    return CramerRaoBound(model_name, q.copy(), list(labels), C_q, std, rms, directions,
                          direction_std, null, fisher, basis, list(segments), count,
                          [np.asarray(z, dtype=float).copy() for z in nuisance])


def range_basis(J: Array) -> Array:
    """Orthonormal basis of the column space of ``J`` (columns equilibrated, SVD cut-off)."""
    if J.shape[1] == 0:
        return np.zeros((J.shape[0], 0))
    d = np.sqrt(np.einsum('ij,ij->j', J, J))
    d = np.where(d > 0.0, d, 1.0)
    U, s, _vt = np.linalg.svd(J / d, full_matrices=False)
    return np.asarray(U[:, s > RANK_RTOL * (s[0] if s.size else 0.0)], dtype=float)
