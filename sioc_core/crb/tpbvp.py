r"""The PMP conditions of one segment as a two-point boundary-value problem (eqs. 6-7).

Unknowns ``x_k, u_k, λ_{k+1}`` per step, given the first state and the last costate;
Newton's method on the block-banded system (a sparse LU), one step for a linear model
with quadratic features (the Hessian of the Hamiltonian: :mod:`sioc_core.hamiltonian`).
The costate is never propagated through ``fx⁻ᵀ`` (singular for the paper's simulation 2).
The sensitivities w.r.t. ``θ = [q, x_start, λ_L]`` follow from the same factor
(implicit-function theorem).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import SuperLU, splu

from sioc_core.errors import NotApplicableError
from sioc_core.hamiltonian import hessian, linear_hessian, slopes
from sioc_core.models import LinearModel

if TYPE_CHECKING:
    from numpy.typing import ArrayLike, NDArray

    from sioc_core.models import Model

    Array = NDArray[np.float64]

__all__ = ['PMPSolution', 'pmp_prediction']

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
