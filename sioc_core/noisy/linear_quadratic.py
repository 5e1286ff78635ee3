"""The pair factor's rows of ``x⁺ = Ax + Bu`` with ``F = ½[x², u²]``, in closed form.

``Hxx = diag(q̂_x)``, ``Huu = diag(q̂_u)``, ``Hxu = 0``, ``Fxᵀq = x ⊙ q_x``,
``Fuᵀq = u ⊙ q_u``: the rows are written from ``A``, ``B`` and ``q̂`` by index maps
computed once (no Jacobian, no Hessian per pair). The same rows as
:class:`~sioc_core.noisy.general.General` gives, faster.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from sioc_core.noisy.linearisation import transition_covariance

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from sioc_core.models import LinearModel
    from sioc_core.noisy.layout import Layout
    from sioc_core.noisy.linearisation import Prepared
    from sioc_core.noisy.pair import Pair

    Array = NDArray[np.float64]

__all__ = ['LinearQuadratic']

_TINY = float(np.finfo(float).tiny)


class LinearQuadratic:
    """The :class:`~sioc_core.noisy.linearisation.Linearisation` of diagonal LQ models."""

    lambda_free = True

    def __init__(self, model: LinearModel, layout: Layout, hard: float) -> None:
        if model.kind != 'diagonal':  # pragma: no cover - the factory checks
            msg = 'LinearQuadratic needs diagonal features'
            raise ValueError(msg)
        self.lay = layout
        self.hard = hard
        self.A, self.B = model.A, model.B
        self.AT = model.A.T.copy()
        self.fu_norm = float(np.linalg.norm(model.B))
        self._f_cov = transition_covariance(model.A, model.B, layout.sigma_x**2,
                                            layout.sigma_u**2)
        self._index_maps()

    def _index_maps(self) -> None:
        """Constant blocks and the index maps of :meth:`blocks`."""
        lay = self.lay
        n, m, c, p = lay.n, lay.m, lay.c, lay.p
        cols = n + m + c + 1
        X, U, XI, LAM, TH = 0, n, n + m, 2 * n + m, 3 * n + m
        A, B = self.A, self.B
        sx, su = lay.sigma_x, lay.sigma_u
        D = np.zeros((n, cols - 1))
        D[:, X:U] = -A * sx
        D[:, U:XI] = -B * su
        D[np.arange(n), XI + np.arange(n)] = sx
        self._Dscale = self.hard / np.sqrt(np.einsum('ij,ij->i', D, D))
        self._Dneg = -self._Dscale
        self._Dc = D * self._Dscale[:, None]
        self._Drhs0 = self._Dneg * (A @ np.zeros(n) + B @ np.zeros(m))  # its rhs at Δz = 0
        # a row without noise (q̂_u = 0) is whitened as if its noise were 1e-10 of its size
        self._qs_floor = 1e-10 * np.sqrt(np.einsum('ij,ij->j', B, B)) + _TINY
        S = np.zeros((m, cols))
        S[:, LAM:TH] = B.T
        self._S0 = S
        col = np.full(lay.n_f, -1, dtype=np.intp)  # θ column of feature j (−1: known)
        col[lay.free] = np.arange(p)
        col_x, col_u = col[:n], col[n:]
        fx_free = np.flatnonzero(col_x >= 0)
        fu_free = np.flatnonzero(col_u >= 0)
        iu = np.arange(m)
        # flat indices into S0 (m, cols) of q_u σ_u, û (Fuᵀq), rhs, and where their values
        # are in blocks' source vector [q ⊙ σ | ẑ | q ⊙ Δz | −shift] (4 blocks)
        nm = n + m
        self._S_idx = np.concatenate((iu * cols + U + iu, fu_free * cols + TH + col_u[fu_free],
                                      iu * cols + cols - 1))
        self._S_src = np.concatenate((n + iu, nm + n + fu_free, 2 * nm + n + iu))
        k = lay.known
        self._known_x = k if k < n else None
        # a known control weight: (its rhs in the source vector, its û there)
        self._ku_src = None if k < n else (2 * nm + k, nm + k)
        lam = n + np.arange(n)
        self._G_idx = np.concatenate((lam * cols + X + np.arange(n),  # q_x σ_x
                                      (n + fx_free) * cols + TH + col_x[fx_free],  # x̂ (Fxᵀq)
                                      np.arange(n) * cols + cols - 1,  # −shift
                                      lam * cols + cols - 1))  # q_x ⊙ Δx
        ix = np.arange(n)
        self._G_src = np.concatenate((ix, nm + fx_free, 3 * nm + ix, 2 * nm + ix))

    def prepare(self, y: Array, w: Array) -> Prepared | None:
        """Nothing to keep of the pair: the rows are closed forms."""
        return None

    def evaluate(self, e: Pair) -> None:
        """``e.f`` (and ``e.point``) at the pair's linearisation point."""
        if e.meas and e.f0 is not None:
            e.f = e.f0
            return
        n = self.lay.n
        e.f = self.A @ (e.y + e.dz[:n]) + self.B @ (e.w + e.dz[n:])
        if e.meas:
            e.f0 = e.f

    def setup(self, G: Array) -> None:
        """The entries of ``G`` that never change."""
        n, m = self.lay.n, self.lay.m
        G[n:2 * n, 2 * n + m:3 * n + m] = self.AT  # λ_k = Aᵀλ' + …

    def blocks(self, e: Pair, shift: Array, A: Array, G: Array, ms: int) -> None:
        """Stationarity, dynamics and ``G``'s λ rows (see the protocol)."""
        n, m = self.lay.n, self.lay.m
        dz, q = e.dz, e.q
        zh = e.yw + dz  # [x̂; û]
        src = np.concatenate((q * self.lay.sxu, zh, q * dz, -shift))
        if ms:  # q_u ⊙ u + Bᵀλ' = 0, its noise q_u σ_u per row; rhs q_u ⊙ Δu (− known)
            if self._ku_src is not None:
                rhs_at, u_at = self._ku_src
                src[rhs_at] -= src[u_at] * self.lay.value
            S = self._S0.copy()
            S.flat[self._S_idx] = src[self._S_src]
            qs = src[n:n + m]
            np.multiply(S, (self.hard / np.maximum(np.abs(qs), self._qs_floor))[:, None],
                        out=A[:m])
        A[ms:ms + n, :-1] = self._Dc  # dynamics (constant but for the rhs)
        if e.meas:
            A[ms:ms + n, -1] = self._Drhs0
        else:
            np.multiply(self._Dneg, self.A @ dz[:n] + self.B @ dz[n:], out=A[ms:ms + n, -1])
        # G: λ_k → Hxx σ_x ε_x + Aᵀλ' + x ⊙ q_x (θ columns) + constants:
        # q_x σ_x, x̂ (free features), −shift, q_x ⊙ Δx
        G.flat[self._G_idx] = src[self._G_src]
        if self._known_x is not None:
            G[n + self._known_x, -1] -= zh[self._known_x] * self.lay.value

    def f_meas(self, e: Pair) -> Array:
        """``f(y, w)``."""
        return np.asarray(self.A @ e.y + self.B @ e.w, dtype=float)

    def f_cov(self, e: Pair) -> Array:
        """Covariance of ``x_{k+1} − f(y_k, w_k)``: constant."""
        return self._f_cov

    def costate(self, e: Pair, q: Array, lam: Array, off: Array) -> Array:
        """``λ_k`` of eq. (6) at the pair's linearisation."""
        n = self.lay.n
        return np.asarray((e.y + e.dz[:n]) * q[:n] + self.AT @ lam + e.q[:n] * off[:n],
                          dtype=float)

    def convex(self, e: Pair, q: Array, lam: Array, tol: float) -> bool:
        """``∂²H/∂u² ≻ 0`` at the pair."""
        qu = q[self.lay.n:]  # Huu = diag(q_u): its eigenvalues are q_u
        return bool(qu.min() > tol * max(float(np.abs(qu).max()), _TINY))

    def lam_norms(self, e: Pair) -> tuple[float, float]:
        """``(‖fu‖, ‖Fu‖)`` at the pair."""
        return self.fu_norm, float(np.linalg.norm(e.w))
