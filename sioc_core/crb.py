r"""Cramér–Rao bound on the weights ``q`` from noisy measurements of ``x`` and ``u``.

Measurement model: the observed pairs are ``x̃_k = x_k + v_k``, ``ũ_k = u_k + w_k``
(``k = 0 … K-1``), with independent Gaussian noise of known standard deviations per
coordinate, ``σ_x`` (n,) and ``σ_u`` (m,). The true pairs are a *prediction*
``(x_k(θ), u_k(θ))`` of a model whose parameters ``θ`` are the free weights plus
nuisance parameters. The Fisher information is ``JᵀJ`` of the whitened predictions
``J = ∂[(x_k/σ_x), (u_k/σ_u)]/∂θ``; the bound on the covariance of any unbiased
estimator is its inverse. The nuisance is projected out (the efficient information of
``q``, ``J_qᵀ(I − P_n)J_q`` with ``P_n`` the projector on the nuisance columns), so
nuisance the data cannot determine costs nothing.

The free weights: with a known element ``q_i = value`` (eq. 17) the others, and the
known element has std 0; with a known norm the tangent space of the sphere at ``q``.

Two prediction models:

- **PMP** (:func:`crb_pmp`): all a method that assumes no horizon can use. Nuisance: the
  first state and the terminal costate. The prediction solves the PMP conditions
  (eqs. 6-7) as one two-point boundary-value system::

      x_{k+1} = f(x_k, u_k)
      Fu(k)ᵀq + fu(k)ᵀλ_{k+1} = 0
      λ_k = Fx(k)ᵀq + fx(k)ᵀλ_{k+1}

  for ``x_1 …, u_0 …, λ_1 …`` given ``x_0`` and the last costate (:func:`pmp_prediction`).
  It is never propagated through ``fx⁻ᵀ`` (singular for the paper's simulation 2).
  Linear models with quadratic features make it linear: Newton converges in one step.
  Nonlinear models take Newton steps; the Hessian of the Hamiltonian
  ``qᵀF + λᵀf`` is taken by central differences of the model's Jacobians (exact for
  :class:`~sioc_core.models.LinearModel`). The derivatives of the prediction w.r.t.
  ``θ`` are exact (implicit-function theorem on the linearised system).

  *Control box* (eq. 18): a step whose control is on a bound has no stationarity and,
  for clipped-controller data, no costate equation across it. Every maximal run of
  interior, consecutive steps is its own PMP segment with its own nuisance (first state,
  last costate); ``q`` is shared. The measurements of active steps carry no
  information on ``q`` and are not used (nor is the dynamics across an active window:
  under this model the unclipped components of an active control are not described).

- **LQR** (:func:`crb_lqr`): the infinite horizon is known (linear systems only).
  Nuisance: ``x_0``. The prediction is the closed loop ``u = clip(−K(q) x)``, ``K`` from
  the discrete algebraic Riccati equation; its derivatives are exact (a discrete
  Lyapunov equation per weight, :func:`lqr_prediction`).

An efficient estimator's error is ``e ~ N(0, C_q)``; :func:`efficient_error` gives the
quantiles of ``‖e‖/‖q‖``. :func:`relative_noise` is the convention "σ times the
per-coordinate std of the clean trajectory".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal, NamedTuple

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import SuperLU, splu

from sioc_core.active import active_steps, interior_runs
from sioc_core.errors import NotApplicableError, SiocError
from sioc_core.hamiltonian import hessian, linear_hessian, slopes
from sioc_core.lqr import gain_derivatives, lqr_gain
from sioc_core.models import LinearModel
from sioc_core.noise_model import stds

if TYPE_CHECKING:
    from collections.abc import Sequence

    from numpy.typing import ArrayLike, NDArray

    from sioc_core.constraints import Box, Normalization
    from sioc_core.models import Model

    Array = NDArray[np.float64]

__all__ = [
    'CramerRaoBound',
    'PMPFit',
    'PMPSolution',
    'active_steps',
    'chart',
    'chart_jacobian',
    'crb_lqr',
    'crb_pmp',
    'efficient_error',
    'fit_pmp',
    'interior_runs',
    'lqr_gain',
    'lqr_prediction',
    'normalise',
    'pmp_prediction',
    'relative_noise',
    'tangent_basis',
]

ModelName = Literal['pmp', 'lqr']

#: Relative singular value below which a direction carries no information.
RANK_RTOL = 1e-10
#: Evaluations allowed to ``scipy.optimize.least_squares`` in a fit.
MAX_NFEV = 100


# --------------------------------------------------------------------------- helpers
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


def tangent_basis(normalization: Normalization, q: ArrayLike) -> Array:
    """Columns spanning the free directions of ``q`` under the normalisation (eq. 17).

    Known element ``i``: the unit vectors ``e_j``, ``j ≠ i``. Known norm: an orthonormal
    basis of ``q^⊥`` (the tangent space of the sphere at ``q``).

    Returns
    -------
    T : ndarray (n_f, n_f - 1)
    """
    qa = np.asarray(q, dtype=float)
    size = qa.shape[0]
    if normalization.index is not None:
        return np.delete(np.eye(size), normalization.index, axis=1)
    _u, _s, vt = np.linalg.svd(qa[None, :])
    return np.asarray(vt[1:].T, dtype=float)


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


# --------------------------------------------------------------------------- the bound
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


def _bound(model_name: ModelName, q: Array, labels: list[str], basis: Array,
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
        U = _range_basis(J_n)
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


# --------------------------------------------------------------------------- PMP model
class PMPSolution(NamedTuple):
    """Solution of one PMP segment and its sensitivities.

    Attributes
    ----------
    xs : ndarray (L, n)
        ``x_0 … x_{L-1}`` of the segment.
    us : ndarray (L, m)
    lams : ndarray (L, n)
        ``λ_1 … λ_L`` (``λ_L`` is the given last costate).
    dxs : ndarray (L, n, n_f + 2n) or None
        ``∂x_k/∂θ``, ``θ = [q, x_0, λ_L]``.
    dus : ndarray (L, m, n_f + 2n) or None
    iterations : int
        Newton steps taken.
    """

    xs: Array
    us: Array
    lams: Array
    dxs: Array | None
    dus: Array | None
    iterations: int


def pmp_prediction(model: Model, q: ArrayLike, x_start: ArrayLike, lam_end: ArrayLike,
                   length: int, guess: tuple[Array, Array] | None = None,
                   derivatives: bool = True, tol: float = 1e-12,
                   max_iter: int = 50) -> PMPSolution:
    """Solve the PMP conditions of one segment as a two-point boundary-value problem.

    Unknowns per step ``k = 0 … L-1``: ``x_k, u_k, λ_{k+1}``; equations::

        x_0 = x_start,   x_k = f(x_{k-1}, u_{k-1})                    (dynamics)
        Fu(k)ᵀq + fu(k)ᵀλ_{k+1} = 0                                   (eq. 7)
        λ_{k+1} = Fx(k+1)ᵀq + fx(k+1)ᵀλ_{k+2},   λ_L = lam_end        (eq. 6)

    Newton's method on the block-banded system (a sparse LU); one step for a linear
    model with quadratic features. The sensitivities follow from the same factor
    (implicit-function theorem): ``∂z/∂θ = −G_z⁻¹ G_θ``.

    Parameters
    ----------
    model : Model
    q : array_like (n_f,)
    x_start, lam_end : array_like (n,)
        First state and last costate ``λ_L`` (the nuisance).
    length : int
        ``L``, number of pairs (≥ 1).
    guess : (xs, us), optional
        Starting trajectory for Newton (default: ``x_start`` held, zero controls).
    derivatives : bool
        Also return ``∂x/∂θ``, ``∂u/∂θ`` with ``θ = [q, x_start, lam_end]``.
    tol : float
        Stop when the residual is below ``tol`` relative to the equations' scale.

    Raises
    ------
    NotApplicableError
        When the linearised system is singular (e.g. a zero control weight) or Newton
        does not converge (a nonlinear model far from the data).
    """
    qa = np.asarray(q, dtype=float)
    x0 = np.asarray(x_start, dtype=float)
    lam_L = np.asarray(lam_end, dtype=float)
    n, m = model.n, model.m
    L = int(length)
    QR = linear_hessian(model, qa) if isinstance(model, LinearModel) else None
    z = _initial_guess(model, qa, x0, lam_L, L, guess)
    z, jac, lu, iterations = _newton(model, qa, x0, lam_L, z, QR, tol, max_iter)
    blocks = z.reshape(L, 2 * n + m)
    xs, us, lams = blocks[:, :n].copy(), blocks[:, n:n + m].copy(), blocks[:, n + m:].copy()
    if not derivatives:
        return PMPSolution(xs, us, lams, None, None, iterations)
    if QR is None or lu is None:  # the Jacobian at the solution
        lu = _factor(_pmp_jacobian(model, qa, xs, us, lams, jac, QR))
    dz = _sensitivities(model, jac, lu, L)
    return PMPSolution(xs, us, lams, dz[:, :n, :].copy(), dz[:, n:n + m, :].copy(), iterations)


def _initial_guess(model: Model, q: Array, x0: Array, lam_L: Array, L: int,
                   guess: tuple[Array, Array] | None) -> Array:
    """``z = [x_k, u_k, λ_{k+1}]_k`` from a guessed trajectory, costates backwards from ``λ_L``.

    Never through ``fx⁻ᵀ``: the backward recursion (eq. 6) needs no inverse.
    """
    if guess is None:
        xs = np.tile(x0, (L, 1))
        us = np.zeros((L, model.m))
    else:
        xs, us = np.array(guess[0], dtype=float), np.array(guess[1], dtype=float)
        xs[0] = x0
    lams = np.empty((L, model.n))
    lams[L - 1] = lam_L
    for k in range(L - 1, 0, -1):
        fx, _fu, Fx, _Fu = model.jacobians(xs[k], us[k])
        lams[k - 1] = Fx.T @ q + fx.T @ lams[k]
    return np.asarray(np.hstack((xs, us, lams)).reshape(-1), dtype=float)


def _newton(model: Model, q: Array, x0: Array, lam_L: Array, z: Array, QR: Array | None,
            tol: float, max_iter: int) -> tuple[Array, list[tuple[Array, Array, Array, Array]],
                                                SuperLU | None, int]:
    """Newton's method with backtracking on the residual norm of the PMP system."""
    n, m = model.n, model.m
    b = 2 * n + m
    L = z.shape[0] // b
    lu: SuperLU | None = None

    def split(v: Array) -> tuple[Array, Array, Array]:
        blocks = v.reshape(L, b)
        return blocks[:, :n], blocks[:, n:n + m], blocks[:, n + m:]

    iterations = 0
    while True:
        xs, us, lams = split(z)
        g, jac = _pmp_residual(model, q, x0, lam_L, xs, us, lams)
        norm = float(np.linalg.norm(g))
        if norm <= tol * _pmp_scale(q, x0, lam_L, jac, xs, us) or (
                QR is not None and iterations >= 2):  # linear: exact after one step
            return z, jac, lu, iterations
        if iterations == max_iter:
            msg = (f'PMP boundary-value problem did not converge in {max_iter} Newton steps '
                   f'(residual {norm:.1e})')
            raise NotApplicableError(msg)
        lu = _factor(_pmp_jacobian(model, q, xs, us, lams, jac, QR))
        step = lu.solve(-g)
        t = 1.0  # backtracking (a nonlinear model far from the solution)
        while True:
            trial = z + t * step
            g_t = _pmp_residual(model, q, x0, lam_L, *split(trial))[0]
            if float(np.linalg.norm(g_t)) < norm or t < 1e-4:
                break
            t *= 0.5
        z = trial
        iterations += 1


def _sensitivities(model: Model, jac: list[tuple[Array, Array, Array, Array]], lu: SuperLU,
                   L: int) -> Array:
    """``∂z/∂θ = −G_z⁻¹ G_θ`` (L, 2n + m, n_f + 2n), ``θ = [q, x_start, λ_L]``."""
    n, m, n_f = model.n, model.m, model.n_f
    b = 2 * n + m
    p = n_f + 2 * n
    Gth = np.zeros((L * b, p))
    for k in range(L):
        r = k * b
        Gth[r + n:r + n + m, :n_f] = jac[k][3].T  # ∂(Fuᵀq)/∂q
        if k < L - 1:
            Gth[r + n + m:r + b, :n_f] = -jac[k + 1][2].T  # −∂(Fxᵀq)/∂q
    Gth[:n, n_f:n_f + n] = -np.eye(n)
    Gth[(L - 1) * b + n + m:L * b, n_f + n:] = -np.eye(n)
    return np.asarray(-lu.solve(Gth).reshape(L, b, p), dtype=float)


def _factor(G: sp.csc_matrix) -> SuperLU:
    try:
        return splu(G)
    except RuntimeError:  # "Factor is exactly singular"
        msg = ('the PMP conditions are singular at these weights (e.g. a zero control '
               'weight): no unique prediction')
        raise NotApplicableError(msg) from None


def _pmp_residual(model: Model, q: Array, x0: Array, lam_L: Array, xs: Array, us: Array,
                  lams: Array) -> tuple[Array, list[tuple[Array, Array, Array, Array]]]:
    """Residuals ``[E1_k, E2_k, E3_k]`` per step and the Jacobians at each pair."""
    L, n = xs.shape
    m = us.shape[1]
    b = 2 * n + m
    g = np.empty(L * b)
    jac = [tuple(np.asarray(a, dtype=float) for a in model.jacobians(xs[k], us[k]))
           for k in range(L)]
    for k in range(L):
        fu, Fu = jac[k][1], jac[k][3]
        r = k * b
        g[r:r + n] = xs[0] - x0 if k == 0 else xs[k] - model.f(xs[k - 1], us[k - 1])
        g[r + n:r + n + m] = Fu.T @ q + fu.T @ lams[k]
        if k < L - 1:
            fx1, _fu1, Fx1, _Fu1 = jac[k + 1]
            g[r + n + m:r + b] = lams[k] - Fx1.T @ q - fx1.T @ lams[k + 1]
        else:
            g[r + n + m:r + b] = lams[k] - lam_L
    return g, jac  # type: ignore[return-value]


def _pmp_scale(q: Array, x0: Array, lam_L: Array,
               jac: list[tuple[Array, Array, Array, Array]], xs: Array, us: Array) -> float:
    """Size of the equations' terms, for a relative stopping rule."""
    big = max(float(np.abs(xs).max(initial=0.0)), float(np.abs(x0).max(initial=0.0)))
    lam = float(np.abs(lam_L).max(initial=0.0))
    feat = max(float(np.abs(Fu.T @ q).max(initial=0.0)) for _fx, _fu, _Fx, Fu in jac)
    return max(big, lam, feat, float(np.abs(us).max(initial=0.0)), 1e-300)


def _pmp_jacobian(model: Model, q: Array, xs: Array, us: Array, lams: Array,
                  jac: list[tuple[Array, Array, Array, Array]],
                  QR: Array | None) -> sp.csc_matrix:
    """``G_z``: the block-banded Jacobian of the residuals w.r.t. ``z = [x_k, u_k, λ_{k+1}]``."""
    L, n = xs.shape
    m = us.shape[1]
    b = 2 * n + m
    rows: list[NDArray[np.intp]] = []
    cols: list[NDArray[np.intp]] = []
    vals: list[Array] = []
    eye_n = np.eye(n)

    def put(r0: int, c0: int, block: Array) -> None:
        rr, cc = np.nonzero(np.ones_like(block, dtype=bool))
        rows.append(rr + r0)
        cols.append(cc + c0)
        vals.append(block.reshape(-1))

    W = [QR if QR is not None else hessian(slopes(model, xs[k], us[k]), q, lams[k])
         for k in range(L)]
    for k in range(L):
        fu = jac[k][1]
        r, c = k * b, k * b
        put(r, c, eye_n)  # E1_k: x_k
        if k > 0:
            fxp, fup, _a, _b = jac[k - 1]
            put(r, c - b, -fxp)
            put(r, c - b + n, -fup)
        put(r + n, c, W[k][n:, :n])  # E2_k: Wux, Wuu, fuᵀ
        put(r + n, c + n, W[k][n:, n:])
        put(r + n, c + n + m, fu.T)
        put(r + n + m, c + n + m, eye_n)  # E3_k: λ_{k+1}
        if k < L - 1:
            fx1 = jac[k + 1][0]
            put(r + n + m, c + b, -W[k + 1][:n, :n])
            put(r + n + m, c + b + n, -W[k + 1][:n, n:])
            put(r + n + m, c + b + n + m, -fx1.T)
    size = L * b
    return sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(size, size))


class _Segment(NamedTuple):
    """Data of one PMP segment: measured pairs and the whitening."""

    start: int
    stop: int
    xs: Array
    us: Array
    wx: Array  # 1/σ_x (n,)
    wu: Array  # 1/σ_u (m,)


def _segment_residual(model: Model, q: Array, seg: _Segment, nuis: Array,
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


def _initial_nuisance(model: Model, q: Array, seg: _Segment) -> Array:
    """``x_start`` = the first measured state; ``λ_L`` from the last stationarity (min-norm)."""
    _fx, fu, _Fx, Fu = model.jacobians(seg.xs[-1], seg.us[-1])
    lam = np.linalg.lstsq(np.asarray(fu, dtype=float).T, -np.asarray(Fu, dtype=float).T @ q,
                          rcond=None)[0]
    return np.concatenate((seg.xs[0], lam))


def _range_basis(J: Array) -> Array:
    """Orthonormal basis of the column space of ``J`` (columns equilibrated, SVD cut-off)."""
    if J.shape[1] == 0:
        return np.zeros((J.shape[0], 0))
    d = np.sqrt(np.einsum('ij,ij->j', J, J))
    d = np.where(d > 0.0, d, 1.0)
    U, s, _vt = np.linalg.svd(J / d, full_matrices=False)
    return np.asarray(U[:, s > RANK_RTOL * (s[0] if s.size else 0.0)], dtype=float)


def _fit_nuisance(model: Model, q: Array, seg: _Segment, nuis: Array | None,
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


def _segments(xs: Array, us: Array, sigma_x: Array, sigma_u: Array, box: Box | None,
              steps: ArrayLike | None, active: ArrayLike | None) -> list[_Segment]:
    interior = ~(active_steps(us, box) if active is None else np.asarray(active, dtype=bool))
    wx, wu = 1.0 / sigma_x, 1.0 / sigma_u
    return [_Segment(a, b, xs[a:b], us[a:b], wx, wu)
            for a, b in interior_runs(xs.shape[0], interior, steps)]


def _check_data(model: Model, xs: ArrayLike, us: ArrayLike, sigma_x: ArrayLike,
                sigma_u: ArrayLike) -> tuple[Array, Array, Array, Array]:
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
    xa, ua, sx, su = _check_data(model, xs, us, sigma_x, sigma_u)
    segs = _segments(xa, ua, sx, su, box, steps, active)
    if not segs:
        msg = 'no interior pair: the PMP model has no stationarity to use'
        raise NotApplicableError(msg)
    T = tangent_basis(normalization, qa)
    blocks = []
    nuisance = []
    for seg in segs:
        z, _r, J_q, J_n = _fit_nuisance(model, qa, seg, None)
        blocks.append((J_q @ T, J_n))
        nuisance.append(z)
    return _bound('pmp', qa, model.labels, T, blocks, [(s.start, s.stop) for s in segs],
                  nuisance)


class PMPFit(NamedTuple):
    """Maximum-likelihood fit of the PMP model to noisy pairs (:func:`fit_pmp`).

    Attributes
    ----------
    q : ndarray (n_f,)
        ``q̂`` (normalised).
    bound : CramerRaoBound
        The bound at ``q̂``: its ``covariance`` is the Gauss–Newton covariance of ``q̂``.
    nuisance : list of ndarray (2n,)
        Per segment, ``[x_start, λ_end]``.
    cost : float
        ``½‖r‖²`` of the whitened residuals.
    scale : float
        ``sqrt(‖r‖² / (M − p))``: about 1 when the stated noise stds are right.
    success : bool
    message : str
    """

    q: Array
    bound: CramerRaoBound
    nuisance: list[Array]
    cost: float
    scale: float
    success: bool
    message: str


def _norm_of(normalization: Normalization) -> float:
    if normalization.norm is None:
        msg = 'normalization has no norm'
        raise SiocError(msg)
    return float(normalization.norm)


def normalise(normalization: Normalization, q: ArrayLike) -> Array:
    """``q`` scaled to the normalisation: known element ``= value``, or norm ``= norm``.

    Raises
    ------
    SiocError
        When the known element of ``q`` is zero (or ``q`` is zero).
    """
    qa = np.asarray(q, dtype=float)
    if normalization.index is not None:
        pivot = float(qa[normalization.index])
        if pivot == 0.0:
            msg = 'q has a zero known element: it cannot be normalised'
            raise SiocError(msg)
        return np.asarray(qa * (normalization.value / pivot), dtype=float)
    size = float(np.linalg.norm(qa))
    if size == 0.0:
        msg = 'q is zero: it cannot be normalised'
        raise SiocError(msg)
    return np.asarray(qa * (_norm_of(normalization) / size), dtype=float)


def chart(normalization: Normalization, q0: Array, T: Array, a: Array) -> Array:
    """``q`` at free coordinates ``a``: ``q0 + T a``, put back on the sphere for a norm."""
    v = q0 + T @ a
    if normalization.norm is not None:
        v = v * (_norm_of(normalization) / float(np.linalg.norm(v)))
    return np.asarray(v, dtype=float)


def chart_jacobian(normalization: Normalization, q0: Array, T: Array, a: Array) -> Array:
    """``∂q/∂a`` of :func:`chart`, shape (n_f, n_f − 1)."""
    if normalization.norm is None:
        return T
    v = q0 + T @ a
    nv = float(np.linalg.norm(v))
    w = v / nv
    return np.asarray((_norm_of(normalization) / nv) * (T - np.outer(w, w @ T)), dtype=float)


class _VarPro:
    """Variable projection for :func:`fit_pmp`: nuisance fitted inside, ``q`` outside."""

    def __init__(self, model: Model, normalization: Normalization, start: Array,
                 segs: list[_Segment]) -> None:
        self.model, self.normalization, self.start, self.segs = model, normalization, start, segs
        self.T = tangent_basis(normalization, start)
        self.nuis: list[Array | None] = [None] * len(segs)
        self.size = sum((g.stop - g.start) * (model.n + model.m) for g in segs)
        self.failed = False
        self._key = b''
        self._value = (np.zeros(0), np.zeros((0, 0)))

    def evaluate(self, a: Array) -> tuple[Array, Array]:
        key = a.tobytes()
        if key == self._key:
            return self._value
        q = chart(self.normalization, self.start, self.T, a)
        dq = chart_jacobian(self.normalization, self.start, self.T, a)
        rs, js = [], []
        nuis = list(self.nuis)
        try:
            for i, seg in enumerate(self.segs):
                z, r, J_q, J_n = _fit_nuisance(self.model, q, seg, nuis[i])
                nuis[i] = z
                U = _range_basis(J_n)
                Ja = J_q @ dq
                rs.append(r)
                js.append(Ja - U @ (U.T @ Ja))  # Kaufman: nuisance projected out
        except (NotApplicableError, np.linalg.LinAlgError):
            self.failed = True
            value = (np.full(self.size, 1e8), np.zeros((self.size, self.T.shape[1])))
        else:
            self.failed = False
            self.nuis = nuis
            value = (np.concatenate(rs), np.vstack(js))
        self._key, self._value = key, value
        return value

    def residuals(self, a: Array) -> Array:
        return self.evaluate(a)[0]

    def jacobian(self, a: Array) -> Array:
        return self.evaluate(a)[1]


def fit_pmp(model: Model, xs: ArrayLike, us: ArrayLike, sigma_x: ArrayLike,
            sigma_u: ArrayLike, normalization: Normalization, q0: ArrayLike,
            box: Box | None = None, steps: ArrayLike | None = None,
            active: ArrayLike | None = None) -> PMPFit:
    """Fit ``q`` and the PMP nuisance to noisy pairs: maximum likelihood under the PMP model.

    Variable projection: for each ``q`` the segments' nuisance is fitted by Gauss–Newton
    (each segment on its own: the problem is separable), and the outer problem in the
    free weights is solved by ``scipy.optimize.least_squares`` with the nuisance-projected
    Jacobian (Kaufman's approximation; the gradient is exact at the inner optimum).

    Parameters
    ----------
    q0 : array_like (n_f,)
        Start (e.g. the robust estimator's or a least-squares estimate); it is
        normalised first.
    Other parameters as for :func:`crb_pmp`.

    Raises
    ------
    NotApplicableError
        No interior pair, or the PMP conditions are singular at the start.
    """
    from scipy.optimize import least_squares  # noqa: PLC0415

    xa, ua, sx, su = _check_data(model, xs, us, sigma_x, sigma_u)
    start = normalise(normalization, q0)
    segs = _segments(xa, ua, sx, su, box, steps, active)
    if not segs:
        msg = 'no interior pair: the PMP model has no stationarity to use'
        raise NotApplicableError(msg)
    vp = _VarPro(model, normalization, start, segs)
    vp.evaluate(np.zeros(vp.T.shape[1]))
    if vp.failed:
        msg = 'the PMP conditions cannot be solved at the start q0'
        raise NotApplicableError(msg)
    res = least_squares(vp.residuals, np.zeros(vp.T.shape[1]), jac=vp.jacobian, method='trf',
                        x_scale='jac', max_nfev=MAX_NFEV, xtol=1e-12, ftol=1e-12, gtol=1e-12)
    q_hat = chart(normalization, start, vp.T, res.x)
    resid = vp.residuals(res.x)
    ok = not vp.failed
    bound = crb_pmp(model, q_hat, xa, ua, sx, su, normalization, box, steps, active)
    cost = 0.5 * float(resid @ resid)
    dof = max(vp.size - vp.T.shape[1] - 2 * model.n * len(segs), 1)
    nuisance = [np.asarray(z, dtype=float) for z in vp.nuis if z is not None]
    return PMPFit(q_hat, bound, nuisance, cost, math.sqrt(2.0 * cost / dof),
                  ok and bool(res.status > 0), str(res.message))


# --------------------------------------------------------------------------- LQR model
def lqr_prediction(model: LinearModel, q: ArrayLike, x0: ArrayLike, steps: int,
                   box: Box | None = None,
                   derivatives: bool = True) -> tuple[Array, Array, Array, Array]:
    """Closed loop ``x⁺ = A x + B u``, ``u = clip(−K(q) x)``, and its exact derivatives.

    Parameters
    ----------
    model : LinearModel
    q : array_like (n_f,)
    x0 : array_like (n,)
    steps : int
        Number of pairs ``K``.
    box : Box, optional
        Controls are clipped to it (a clipped component has zero derivative).
    derivatives : bool
        Also return the sensitivities w.r.t. ``θ = [q, x0]``.

    Returns
    -------
    xs : ndarray (K, n)
    us : ndarray (K, m)
    dxs : ndarray (K, n, n_f + n)
        ``∂x_k/∂θ`` (``(K, n, 0)`` without ``derivatives``).
    dus : ndarray (K, m, n_f + n)

    Raises
    ------
    NotApplicableError
        No stabilising Riccati solution (see :func:`lqr_gain`).
    """
    qa = np.asarray(q, dtype=float)
    x = np.asarray(x0, dtype=float).copy()
    K, P = lqr_gain(model, qa)
    A, B = model.A, model.B
    n, m, n_f = model.n, model.m, model.n_f
    lo = -np.inf if box is None or box.u_min is None else box.u_min
    hi = np.inf if box is None or box.u_max is None else box.u_max
    xs = np.empty((steps, n))
    us = np.empty((steps, m))
    p = n_f + n if derivatives else 0
    dxs = np.empty((steps, n, p))
    dus = np.empty((steps, m, p))
    dK = gain_derivatives(model, qa, K, P) if derivatives else np.zeros((0, m, n))
    dK_flat = dK.reshape(-1, n)
    dx = np.hstack((np.zeros((n, n_f)), np.eye(n)))
    for k in range(steps):
        v = -K @ x
        u = np.clip(v, lo, hi)
        xs[k], us[k] = x, u
        if derivatives:
            free = (v > lo) & (v < hi)
            du = -K @ dx
            du[:, :n_f] -= (dK_flat @ x).reshape(n_f, m).T
            du[~free] = 0.0
            dxs[k], dus[k] = dx, du
            dx = A @ dx + B @ du
        x = A @ x + B @ u
    return xs, us, dxs, dus


def crb_lqr(model: Model, q: ArrayLike, x0: ArrayLike, steps: int | Sequence[int],
            sigma_x: ArrayLike, sigma_u: ArrayLike, normalization: Normalization,
            box: Box | None = None) -> CramerRaoBound:
    """Cramér–Rao bound on ``q`` under the LQR model (infinite horizon known).

    Parameters
    ----------
    model : LinearModel
    q : array_like (n_f,)
    x0 : array_like (n,) or (R, n)
        Initial state of each run (a run: consecutive pairs; the nuisance).
    steps : int or sequence of int
        Pairs per run.
    sigma_x, sigma_u : array_like
        Absolute noise stds (per coordinate, or one value).
    normalization : Normalization
    box : Box, optional
        The closed loop is clipped to it.

    Raises
    ------
    NotApplicableError
        For a user (nonlinear) model, or weights without a stabilising Riccati solution.
    """
    if not isinstance(model, LinearModel):
        msg = 'the LQR model needs a linear system (system.A, system.B)'
        raise NotApplicableError(msg)
    qa = np.asarray(q, dtype=float)
    x0s = np.atleast_2d(np.asarray(x0, dtype=float))
    lengths = [int(steps)] if isinstance(steps, (int, np.integer)) else [int(s) for s in steps]
    if len(lengths) != x0s.shape[0] or x0s.shape[1] != model.n:
        msg = f'x0 must be ({len(lengths)}, {model.n}) for {len(lengths)} runs; got {x0s.shape}'
        raise SiocError(msg)
    sx = stds('sigma_x', sigma_x, model.n)
    su = stds('sigma_u', sigma_u, model.m)
    T = tangent_basis(normalization, qa)
    blocks = []
    runs = []
    offset = 0
    n_f = model.n_f
    for x_init, length in zip(x0s, lengths, strict=True):
        _xs, _us, dxs, dus = lqr_prediction(model, qa, x_init, length, box)
        J = np.concatenate(((dxs / sx[None, :, None]).reshape(length * model.n, -1),
                            (dus / su[None, :, None]).reshape(length * model.m, -1)))
        blocks.append((J[:, :n_f] @ T, J[:, n_f:]))
        runs.append((offset, offset + length))
        offset += length
    return _bound('lqr', qa, model.labels, T, blocks, runs, list(x0s))
