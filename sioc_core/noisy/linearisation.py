"""The typed linearisation protocol: what the estimator needs of a model at a pair.

:class:`Linearisation` is the one interface between the estimator and the model; the
estimator never asks which kind of model it has. Two implementations:

- :class:`~sioc_core.noisy.general.General`: any model. The rows come from a
  :class:`Point` (Jacobians and the Hessian of the Hamiltonian) evaluated by
  :class:`Taylor` (central differences once per pair at the measurement, first-order
  Taylor anywhere near it) or, for a :class:`~sioc_core.models.LinearModel`, by
  :class:`ClosedForm`;
- :class:`~sioc_core.noisy.linear_quadratic.LinearQuadratic`: ``x⁺ = Ax + Bu`` with
  diagonal quadratic features, whose rows are written in closed form from ``A``, ``B``
  and ``q̂`` (the fast path).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np

from sioc_core import hamiltonian
from sioc_core.models import quadratic_weights
from sioc_core.noisy.point import Point, Prepared

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from sioc_core.models import LinearModel, Model
    from sioc_core.noisy.pair import Pair

    Array = NDArray[np.float64]

__all__ = ['ClosedForm', 'Linearisation', 'Point', 'Prepared', 'Taylor', 'positive_definite',
           'transition_covariance']


class Linearisation(Protocol):
    """What :class:`~sioc_core.noisy.NoisyPMP` needs of a model (see the module docstring).

    Rows and ``G`` have the columns ``[ε_x, ε_u | ε_ξ', λ', θ | rhs]``
    (:mod:`sioc_core.noisy.layout`).
    """

    #: the rows at the measurement do not depend on ``λ̂`` (linear dynamics)
    lambda_free: bool

    def prepare(self, y: Array, w: Array) -> Prepared | None:
        """What :meth:`evaluate` needs of a new pair, computed once at its measurement."""
        ...

    def evaluate(self, e: Pair) -> None:
        """Evaluate the model at ``e``'s linearisation point: sets ``e.f`` (and ``e.point``)."""
        ...

    def setup(self, G: Array) -> None:
        """Write the entries of the prior's map ``G`` that never change."""
        ...

    def blocks(self, e: Pair, shift: Array, A: Array, G: Array, ms: int) -> None:
        """Stationarity (``ms`` rows, eq. 7) and dynamics rows into ``A``; ``G``'s λ rows.

        ``G`` maps the prior's ``[ε_ξ, λ_k, θ | b]`` to the pair's columns, with
        ``λ_k = Fxᵀq + fxᵀλ' + Hxx Δx + Hxu Δu`` (eq. 6) and ``ε_ξ = ε_x + shift``.
        """
        ...

    def f_meas(self, e: Pair) -> Array:
        """``f(y, w)`` at the measurement."""
        ...

    def f_cov(self, e: Pair) -> Array:
        """Covariance of ``x_{k+1} − f(y_k, w_k)`` under the noise model.

        ``diag(σ_x²) + fx diag(σ_x²) fxᵀ + fu diag(σ_u²) fuᵀ``: the next state's own noise
        and the noise of ``(y_k, w_k)`` carried through ``f`` (the jump test's).
        """
        ...

    def costate(self, e: Pair, q: Array, lam: Array, off: Array) -> Array:
        """``λ_k`` of eq. (6) at ``e``'s linearisation, ``off`` the smoothed − linearised."""
        ...

    def convex(self, e: Pair, q: Array, lam: Array, tol: float) -> bool:
        """``∂²H/∂u² ≻ 0`` (smallest eigenvalue above ``tol`` times the largest)."""
        ...

    def lam_norms(self, e: Pair) -> tuple[float, float]:
        """``(‖fu‖, ‖Fu‖)`` at the pair: the size stationarity implies for ``λ``."""
        ...


def positive_definite(H: Array, tol: float) -> bool:
    """Smallest eigenvalue of the symmetric part above ``tol`` times the largest |·|."""
    eig = np.linalg.eigvalsh(0.5 * (H + H.T))
    return bool(eig[0] > tol * max(float(np.abs(eig).max()), float(np.finfo(float).tiny)))


def transition_covariance(fx: Array, fu: Array, var_x: Array, var_u: Array) -> Array:
    """``diag(var_x) + fx diag(var_x) fxᵀ + fu diag(var_u) fuᵀ``."""
    return np.asarray(np.diag(var_x) + (fx * var_x) @ fx.T + (fu * var_u) @ fu.T, dtype=float)


class Taylor:
    """Points of a general model near a pair's measurement.

    The Jacobians and their derivatives (central differences) are taken once per pair at
    the measurement; any nearby point follows by first-order Taylor (``O(σ²)`` errors,
    exact at the measurement itself).
    """

    exact = False

    def __init__(self, model: Model) -> None:
        self.model = model
        self.n, self.m, self.n_f = model.n, model.m, model.n_f

    def prepare(self, y: Array, w: Array) -> Prepared | None:
        """Jacobians and their derivatives at the measurement."""
        return Prepared(hamiltonian.slopes(self.model, y, w),
                        np.asarray(self.model.f(y, w), dtype=float))

    def at(self, prep: Prepared | None, y: Array, w: Array, dz: Array, q: Array,
           lam: Array) -> Point:
        """The linearisation at ``(y, w) + dz`` (``dz = [Δx; Δu]``) for ``q̂``, ``λ̂``."""
        pr = _prepared(prep)
        sl = pr.slopes
        n, size = self.n, dz.shape[0]
        H = hamiltonian.hessian(sl, q, lam)
        if not dz.any():  # at the measurement: the Taylor terms are exactly zero
            Jf_at, JF_at, f = sl.Jf, sl.JF, pr.f0
        else:
            row = dz.reshape(1, size)  # Σ_j Δz_j ∂J/∂z_j (np.tensordot(dz, dJ, axes=(0, 0)))
            dJf_dz = np.dot(row, sl.DJf.reshape(size, -1)).reshape(n, size)
            Jf_at = sl.Jf + dJf_dz
            JF_at = sl.JF + np.dot(row, sl.DJF.reshape(size, -1)).reshape(self.n_f, size)
            f = pr.f0 + sl.Jf @ dz + 0.5 * dJf_dz @ dz
        return Point(Jf_at[:, :n], Jf_at[:, n:], JF_at[:, :n].T.copy(),
                     JF_at[:, n:].T.copy(), H[:n, :n], H[n:, :n], H[n:, n:], f)

    def huu(self, prep: Prepared | None, q: Array, lam: Array) -> Array:
        """``∂²H/∂u²`` of :meth:`at` (it does not depend on ``Δz``)."""
        return hamiltonian.control_hessian(_prepared(prep).slopes, q, lam, self.n)


class ClosedForm:
    """Points of ``x⁺ = Ax + Bu`` with quadratic features: everything in closed form."""

    exact = True

    def __init__(self, model: LinearModel) -> None:
        self.model = model
        self.n, self.m = model.n, model.m
        self.A, self.B = model.A, model.B

    def prepare(self, y: Array, w: Array) -> Prepared | None:
        """Jacobians and their derivatives at the measurement."""
        return None

    def at(self, prep: Prepared | None, y: Array, w: Array, dz: Array, q: Array,
           lam: Array) -> Point:
        """The linearisation at ``(y, w) + dz`` for ``q̂``, ``λ̂``."""
        n = self.n
        x, u = y + dz[:n], w + dz[n:]
        fx, fu, Fx, Fu = self.model.jacobians(x, u)
        Q, R = quadratic_weights(q, n, self.m, self.model.kind)
        return Point(fx, fu, np.asarray(Fx).T.copy(), np.asarray(Fu).T.copy(), Q,
                     np.zeros((self.m, n)), R, self.A @ x + self.B @ u)

    def huu(self, prep: Prepared | None, q: Array, lam: Array) -> Array:
        """``R`` of ``q``: the (constant) control block of the Hessian."""
        return hamiltonian.linear_control_hessian(self.model, q)


def _prepared(prep: Prepared | None) -> Prepared:
    if prep is None:  # pragma: no cover - Taylor always prepares
        msg = 'pair not prepared'
        raise RuntimeError(msg)
    return prep
