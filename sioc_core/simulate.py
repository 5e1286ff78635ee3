"""Optimal trajectories to estimate from: closed-loop LQR, finite-horizon LQR.

These generate the data of the paper's simulations (eqs. 19-20): ``u = -K x`` with
``K`` from the Riccati equation on the true weights (:func:`sioc_core.lqr.lqr_gain`, the
numbers of ``control.dlqr``), clipped to the control box.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from sioc_core.differences import partials
from sioc_core.lqr import lqr_gain
from sioc_core.models import LinearModel, quadratic_weights

if TYPE_CHECKING:
    from numpy.typing import ArrayLike, NDArray

    from sioc_core.constraints import Box
    from sioc_core.models import Model

    Array = NDArray[np.float64]

__all__ = ['clip', 'dlqr_gain', 'finite_horizon_lqr', 'lqr_step', 'optimal_trajectory',
           'reference_lqr', 'simulate_lqr']


def dlqr_gain(model: LinearModel, q_true: ArrayLike) -> Array:
    """Infinite-horizon LQR gain ``K`` (``u = -K x``) for the weights ``q_true``.

    :func:`sioc_core.lqr.lqr_gain`'s ``K``: the same numbers as
    ``control.dlqr(A, B, Q, R)`` (whose ``Σ xᵀQx + uᵀRu`` has the minimiser of
    ``Σ q_trueᵀF = Σ ½(xᵀQx + uᵀRu)``), bit for bit.

    Raises
    ------
    NotApplicableError
        When the weights give no stabilising solution (the caller names the key).
    """
    return lqr_gain(model, q_true)[0]


def clip(u: Array, box: Box | None) -> Array:
    """``u`` clipped to the box (``None``: unchanged)."""
    if box is None:
        return u
    lo = -np.inf if box.u_min is None else box.u_min
    hi = np.inf if box.u_max is None else box.u_max
    return np.clip(u, lo, hi)


def lqr_step(model: LinearModel, K: Array, x: Array, box: Box | None = None,
             ) -> tuple[Array, Array]:
    """One closed-loop step: ``u = clip(-K x)`` and ``x⁺ = A x + B u``; returns ``(u, x⁺)``."""
    u = clip(-K @ x, box)
    x_next: Array = model.A @ x + model.B @ u
    return u, x_next


def simulate_lqr(model: LinearModel, K: ArrayLike, x0: ArrayLike, steps: int,
                 box: Box | None = None, noise_std: float | ArrayLike = 0.0,
                 rng: np.random.Generator | None = None,
                 switch: tuple[int, ArrayLike] | None = None,
                 control_std: float | ArrayLike | None = None) -> tuple[Array, Array]:
    """Closed loop ``x⁺ = A x + B u``, ``u = clip(-K x)``.

    Parameters
    ----------
    model : LinearModel
    K : array_like, shape (m, n)
    x0 : array_like, shape (n,)
    steps : int
        Number of pairs ``(x_k, u_k)``, ``k = 0 … steps-1``.
    box : Box, optional
        Controls are clipped to it.
    noise_std : float or array_like (n,)
        Standard deviation of Gaussian noise added to the *observed* x (and u, unless
        ``control_std``); the system itself evolves noise-free. The x noise is drawn
        first, then the u noise.
    rng : numpy.random.Generator, optional
    switch : (int, array_like (m, n)), optional
        ``(N, K₂)``: from pair ``N`` on the loop is ``u = clip(-K₂ x)``, from the state
        reached (weights that change mid-run).
    control_std : float or array_like (m,), optional
        Standard deviation of the noise on the observed u (default ``noise_std``).

    Returns
    -------
    xs : ndarray (steps, n)
    us : ndarray (steps, m)
    """
    K = np.asarray(K, dtype=float)
    K_after, at = (K, steps) if switch is None else (np.asarray(switch[1], dtype=float),
                                                     int(switch[0]))
    x = np.asarray(x0, dtype=float).copy()
    xs = np.empty((steps, model.n))
    us = np.empty((steps, model.m))
    for k in range(steps):
        xs[k] = x
        us[k], x = lqr_step(model, K if k < at else K_after, x, box)
    sx = np.broadcast_to(np.asarray(noise_std, dtype=float), (model.n,))
    su = np.broadcast_to(np.asarray(noise_std if control_std is None else control_std,
                                    dtype=float), (model.m,))
    if np.any(sx > 0.0) or np.any(su > 0.0):
        rng = rng if rng is not None else np.random.default_rng()
        xs = xs + rng.normal(0.0, sx, xs.shape)
        us = us + rng.normal(0.0, su, us.shape)
    return xs, us


def finite_horizon_lqr(model: LinearModel, q_true: ArrayLike, x0: ArrayLike,
                       steps: int) -> tuple[Array, Array]:
    """Optimal pairs of the finite-horizon problem ``min Σ_{k=0}^{K} q_trueᵀF(x_k, u_k)``.

    Backward Riccati recursion with ``P_{K+1} = 0`` (so ``λ_{K+1} = 0``), giving
    time-varying gains ``K_k``: the data carry more than one gain's worth of
    information (enough to identify ``full`` features). ``K = steps - 1``.
    """
    Q, R = quadratic_weights(q_true, model.n, model.m, model.kind)
    A, B = model.A, model.B
    P = np.zeros((model.n, model.n))
    gains = []
    for _ in range(steps):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = Q + A.T @ P @ (A - B @ K)
        P = 0.5 * (P + P.T)
        gains.append(K)
    gains.reverse()
    x = np.asarray(x0, dtype=float).copy()
    xs = np.empty((steps, model.n))
    us = np.empty((steps, model.m))
    for k, K in enumerate(gains):
        u = -K @ x
        xs[k], us[k] = x, u
        x = A @ x + B @ u
    return xs, us


def _rollout(model: Model, x0: Array, us: Array) -> Array:
    xs = np.empty((us.shape[0] + 1, model.n))
    xs[0] = x0
    for k, u in enumerate(us):
        xs[k + 1] = model.f(xs[k], u)
    return xs


def _cost_and_gradient(model: Model, q: Array, x0: Array, us: Array) -> tuple[float, Array]:
    """``J = Σ_{k=0}^{K} qᵀF(x_k, u_k)`` and ``∂J/∂u_k = Fuᵀq + fuᵀλ_{k+1}`` (eqs. 6-7)."""
    xs = _rollout(model, x0, us)
    cost = 0.0
    grad = np.empty_like(us)
    lam = np.zeros(model.n)  # λ_{K+1} = 0 on a finite horizon
    for k in range(us.shape[0] - 1, -1, -1):
        x, u = xs[k], us[k]
        fx, fu, Fx, Fu = model.jacobians(x, u)
        cost += float(q @ model.F(x, u))
        grad[k] = Fu.T @ q + fu.T @ lam
        lam = Fx.T @ q + fx.T @ lam  # costate, eq. (6)
    return cost, grad


def optimal_trajectory(model: Model, q_true: ArrayLike, x0: ArrayLike, steps: int,
                       tol: float = 1e-13) -> tuple[Array, Array]:
    """Pairs of the finite-horizon optimum ``min Σ_{k=0}^{K} q_trueᵀF(x_k, u_k)``, any model.

    Direct shooting over ``u_0 … u_K`` (``K = steps - 1``): BFGS, then Newton steps on the
    stationarity conditions until ``‖∂J/∂u‖`` is below ``tol`` relative to its start, so
    the pairs satisfy the PMP (eqs. 6-7) to near machine precision (with analytic
    Jacobians; finite differences limit it to about 1e-8). Unconstrained.

    Raises
    ------
    ValueError
        If the optimisation does not reach the tolerance (non-convex or unbounded cost).
    """
    from scipy.optimize import minimize  # noqa: PLC0415

    q = np.asarray(q_true, dtype=float)
    x0 = np.asarray(x0, dtype=float)
    shape = (steps, model.m)

    def fun(flat: Array) -> tuple[float, Array]:
        cost, grad = _cost_and_gradient(model, q, x0, flat.reshape(shape))
        return cost, grad.ravel()

    flat = minimize(fun, np.zeros(steps * model.m), jac=True, method='BFGS',
                    options={'gtol': 1e-10, 'maxiter': 5000}).x
    g0 = max(float(np.linalg.norm(fun(np.zeros_like(flat))[1])), 1e-300)
    for _ in range(20):  # Newton on ∇J = 0 with a central-difference Hessian
        grad = fun(flat)[1]
        if np.linalg.norm(grad) <= tol * g0:
            break
        h = 1e-6 * max(1.0, float(np.abs(flat).max()))
        hess = partials(lambda v: fun(v)[1], flat, np.full(flat.size, h)).T
        flat = flat - np.linalg.solve(0.5 * (hess + hess.T), grad)
    grad = fun(flat)[1]
    if np.linalg.norm(grad) > 1e-6 * g0:
        msg = f'optimal_trajectory did not converge (|grad| = {np.linalg.norm(grad):.1e})'
        raise ValueError(msg)
    us = flat.reshape(shape)
    return _rollout(model, x0, us)[:-1], us


def _solve_ld(a: NDArray[np.longdouble], b: NDArray[np.longdouble]) -> NDArray[np.longdouble]:
    """``a⁻¹ b`` to extended precision: float64 solves, residuals in long double."""
    a64 = a.astype(float)
    x = np.linalg.solve(a64, b.astype(float)).astype(np.longdouble)
    for _ in range(4):  # iterative refinement
        x = x + np.linalg.solve(a64, (b - a @ x).astype(float)).astype(np.longdouble)
    return x


def random_system(seed: int, n: int = 4, m: int = 2) -> tuple[LinearModel, Array, Array]:
    """A random stable linear system, its weights and an initial state.

    The random family of the benchmarks and tests: ``A`` normal, scaled to a spectral
    radius uniform in [0.6, 0.95] and redrawn until ``σ_min(A) > 10⁻³ σ_max(A)``; ``B``
    normal; ``q`` (diagonal features: ``n`` state weights, then ``m`` control weights)
    uniform in [0.5, 5] with the last weight ``1`` (the known one); ``x0 = 2 · normal``.

    Parameters
    ----------
    seed : int
        Seed of ``numpy.random.default_rng``.
    n, m : int
        State and control dimensions.

    Returns
    -------
    model : LinearModel
    q : ndarray (n + m,)
    x0 : ndarray (n,)
    """
    rng = np.random.default_rng(seed)
    while True:
        A = rng.normal(size=(n, n))
        A *= rng.uniform(0.6, 0.95) / np.max(np.abs(np.linalg.eigvals(A)))
        s = np.linalg.svd(A, compute_uv=False)
        if s[-1] > 1e-3 * s[0]:
            break
    B = rng.normal(size=(n, m))
    q = rng.uniform(0.5, 5.0, n + m)
    q[-1] = 1.0
    return LinearModel(A, B), q, 2.0 * rng.normal(size=n)


def reference_lqr(model: LinearModel, q: Array, x0: Array, steps: int,
                  box: Box | None = None) -> tuple[Array, Array]:
    """Noiseless closed-loop LQR pairs, optimal for ``q`` to the last bit of float64.

    The certificate's promise is about noiseless data: pairs that satisfy the PMP
    (eqs. 6-7) up to their rounding to float64. ``control.dlqr`` solves the Riccati
    equation only to ``eps · cond`` — measured up to ~500 eps in ``K`` on systems with
    nearly parallel columns of ``B``, which makes the data optimal for slightly
    different weights. Here the discrete Riccati
    equation is refined by Newton steps (Hewer's iteration, Lyapunov equations solved
    through their Kronecker form) in long double, and so is the closed loop
    ``x⁺ = A x + B clip(−K x)``: each returned entry is rounded once (eps-relative,
    which is what "noiseless" means here). A float64 closed loop is not that precise:
    ``u = −K x`` and ``A x + B u`` cancel, so their rounding is eps relative to
    ``‖K‖‖x‖``, not to ``|u|`` (measured: errors up to 220 × the bound on such data).

    Where ``np.longdouble`` is float64 (some platforms) this is float64 arithmetic.

    Returns
    -------
    xs : ndarray (steps, n)
    us : ndarray (steps, m)

    Raises
    ------
    NotApplicableError, numpy.linalg.LinAlgError
        When the Riccati equation has no stabilising solution for these weights
        (:func:`sioc_core.lqr.lqr_gain`) or its refinement is singular.
    """
    Q64, R64 = quadratic_weights(q, model.n, model.m, model.kind)
    P = np.asarray(lqr_gain(model, q)[1], dtype=np.longdouble)  # the float64 start
    ld = np.longdouble
    A, B = model.A.astype(ld), model.B.astype(ld)
    Q, R = Q64.astype(ld), R64.astype(ld)
    n = model.n
    eye = np.eye(n * n)
    for _ in range(4):  # Newton on the DARE residual
        K = _solve_ld(R + B.T @ P @ B, B.T @ P @ A)
        Ac = A - B @ K
        res = Q + A.T @ P @ Ac - P  # DARE residual with the current gain
        if float(np.max(np.abs(res))) <= 1e-19 * float(np.max(np.abs(P))):
            break
        # Ac'ΔP Ac − ΔP = −res, vec form (column-major): (Acᵀ⊗Acᵀ − I) vec ΔP = −vec res
        kron: NDArray[np.longdouble] = np.kron(Ac.T, Ac.T) - eye.astype(ld)
        dP = _solve_ld(kron, -res.reshape(-1, order='F')).reshape(n, n, order='F')
        P = P + 0.5 * (dP + dP.T)
    K = _solve_ld(R + B.T @ P @ B, B.T @ P @ A)
    lo = None if box is None or box.u_min is None else box.u_min.astype(ld)
    hi = None if box is None or box.u_max is None else box.u_max.astype(ld)
    x = np.asarray(x0, dtype=ld)
    xs = np.empty((steps, n))
    us = np.empty((steps, model.m))
    for k in range(steps):
        u = -K @ x
        if lo is not None:
            u = np.maximum(u, lo)
        if hi is not None:
            u = np.minimum(u, hi)
        xs[k], us[k] = x, u  # the only rounding of the data
        x = A @ x + B @ u
    return xs, us
