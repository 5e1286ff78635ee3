"""What the factor says, as the record reports it: ``dim``, covariance, stats, certificate.

All functions of the current factor ``R`` (separator ``(ε_ξ, λ, θ)``) and the layout; the
estimator only calls them.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from scipy import special
from scipy.linalg import lapack

from sioc_core.certificate import Verdict
from sioc_core.noisy.srif import covariance as marginal_covariance

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from sioc_core.models import Model
    from sioc_core.noisy.layout import Layout
    from sioc_core.noisy.pair import Pair
    from sioc_core.noisy.tuning import Tuning

    Array = NDArray[np.float64]

__all__ = ['DofCount', 'Fit', 'certify', 'covariance', 'dim', 'estimate', 'published',
           'statistics']


def dim(R: Array, lay: Layout, a_lam: float, s: float, dim_std: float) -> tuple[int, float]:
    """``1 +`` the undetermined directions of ``[λ; θ]``, and ``gap``.

    ``M``: the square-root information of ``[λ; θ]`` (``ξ`` marginalised: the triangle's
    lower rows) scaled by ``a_lam`` (``λ``) and ``|value|`` (``θ``). ``gap = 1/‖M⁻¹‖_F``,
    a lower bound on its smallest singular value (the scaled std of the weakest
    direction is at most ``1/gap``); when ``gap ≥ 1/dim_std`` every direction is
    determined, else the singular values are counted.
    """
    n, c = lay.n, lay.c
    a_lam = a_lam if a_lam > 0.0 else lay.a_q
    width = c - n
    scales = np.full(n + lay.p, lay.a_q)
    scales[:n] = a_lam
    if R.shape[0] == c:
        M = R[n:, n:] * scales
        Mi, info = lapack.dtrtri(M)
        if info == 0:
            fro = float(np.sqrt(np.einsum('ij,ij->', Mi, Mi))) * s
            if math.isfinite(fro) and fro > 0.0 and fro <= dim_std:
                return 1, 1.0 / fro
    M = (R[n:, n:] if R.shape[0] > n else np.zeros((0, width))) * scales
    sv = np.zeros(width)
    if M.shape[0]:
        vals = lapack.dgesdd(np.asfortranarray(M), compute_uv=0)[1]
        sv[:vals.shape[0]] = vals
    sv /= s
    undetermined = int(np.count_nonzero(sv < 1.0 / dim_std))
    inv = sv[sv > 0.0]
    gap = (0.0 if undetermined or inv.shape[0] < width
           else 1.0 / float(np.sqrt(np.sum(1.0 / (inv * inv)))))
    return 1 + undetermined, gap


def covariance(R: Array, lay: Layout, s: float) -> Array | None:
    """Covariance of ``q̂`` (n_f, n_f) in the internal chart, scaled by ``ŝ²``."""
    Cth = marginal_covariance(R, 2 * lay.n)
    if Cth is None:
        return None
    C = np.zeros((lay.n_f, lay.n_f))
    C[lay.free_ix] = Cth
    return np.asarray(C * (s * s), dtype=float)


def published(q: Array, C: Array, lay: Layout, F: Array) -> tuple[Array, Array]:
    """``(q̂, C)`` in the user's normalisation (eq. 17).

    Known norm: ``q̂ = ± norm · q/‖q‖`` with the sign of a non-negative stage cost
    (``q̂ᵀF``, ``F`` the features at the newest pair), and ``C``
    mapped by its Jacobian ``(norm/‖q‖)(I − ûûᵀ)``: the covariance projected on the
    sphere's tangent space.
    """
    if lay.norm is None:
        return q, C
    size = float(np.linalg.norm(q))
    unit = q / size
    J = (np.eye(lay.n_f) - np.outer(unit, unit)) * (lay.norm / size)
    out = lay.norm * unit
    cost = float(out @ F)
    if cost < 0.0 or (cost == 0.0 and out[np.argmax(np.abs(out))] < 0.0):
        out = -out
    return out, J @ C @ J.T


class Fit(NamedTuple):
    """An estimate from the separator ``z``: ``q`` internal and published, ``C``, std, rel."""

    z: Array
    q_z: Array
    q: Array
    C: Array
    std: Array
    rel: float


def estimate(z: Array, R: Array, lay: Layout, s: float, model: Model, e: Pair) -> Fit | None:
    """:class:`Fit` at ``z`` (``None``: singular factor); ``e`` the newest pair (eq. 17)."""
    C = covariance(R, lay, s)
    if C is None:
        return None
    q_z = lay.q_of(z)
    q, C = (q_z, C) if lay.norm is None else published(
        q_z, C, lay, np.asarray(model.F(e.y, e.w), dtype=float))
    std = np.sqrt(np.maximum(C.diagonal(), 0.0))  # (np.clip's overhead is 10x)
    rel = math.sqrt(max(float(C.trace()), 0.0)) / math.sqrt(float(q.dot(q)))  # ‖q‖, as norm
    return Fit(z, q_z, q, C, std, rel)


def statistics(info_gap: float, rss: float, dof: int, rel: float) -> dict[str, float]:
    """The ``stats`` of an identification (docs/comparison.md), in ``NoisyPMP.stats_keys``' order.

    ``info_gap`` as :func:`dim` gives it, ``rss_per_dof`` (only with ``dof ≥ 1``) and
    ``rel_std``, the relative rms standard error ``Fit.rel``.
    """
    out = {'info_gap': info_gap}
    if dof > 0:
        out['rss_per_dof'] = rss / dof
    out['rel_std'] = rel
    return out


def certify(tun: Tuning, rel: float, moved: float, far: float, scale: str, rss: float,
            dof: int) -> Verdict:
    """The certificate of :class:`~sioc_core.noisy.NoisyPMP`: the first failed condition."""
    if not rel <= tun.cert_rms:
        return Verdict(False, f'relative rms std {rel:.2g} > {tun.cert_rms}')
    if moved > 1.0:
        return Verdict(False, 'linearisation not converged')
    if far > tun.cert_lin:
        return Verdict(False, f'older pairs linearised far from the estimate: '
                              f'relative distance {far:.2g} > {tun.cert_lin}')
    if scale == 'given':
        if dof < 1:
            return Verdict(False, 'no degrees of freedom to check the residuals')
        limit = float(special.chdtri(dof, tun.cert_chi2))
        if rss > limit:
            return Verdict(False, f'residuals inconsistent with the noise: '
                                  f'RSS {rss:.3g} > {limit:.3g}')
    return Verdict(True, 'certified')


class DofCount:
    """Measurements and fitted parameters of a segment (the dof of ``scale='estimate'``).

    Parameters fitted: the free weights, one first state per unbroken state sequence, one
    last costate per run of interior pairs (at most ``m`` per interior pair of the run)
    and the free control of every active pair.
    """

    __slots__ = ('lam_run', 'm', 'n', 'params', 'soft')

    def __init__(self, n: int, m: int, p: int) -> None:
        self.n, self.m = n, m
        self.soft = 0  # scalar measurements of the segment
        self.params = p  # parameters fitted
        self.lam_run = 0  # interior pairs in the current costate run

    @property
    def dof(self) -> int:
        """Measurements less parameters fitted."""
        return self.soft - self.params

    def count(self, e: Pair) -> None:
        """Count pair ``e``."""
        n, m = self.n, self.m
        self.soft += n + m
        if e.start:
            self.params += n  # a first state
            self.lam_run = 0
        if not e.interior:
            self.params += m  # the control of an active pair is free
            self.lam_run = 0
            return
        before = min(n, m * self.lam_run)
        self.lam_run += 1
        self.params += min(n, m * self.lam_run) - before  # the run's last costate
