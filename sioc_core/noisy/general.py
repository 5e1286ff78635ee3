"""The pair factor's rows for any model, from its :class:`~sioc_core.noisy.linearisation.Point`."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from sioc_core.noisy.linearisation import (
    ClosedForm,
    Point,
    Taylor,
    positive_definite,
    transition_covariance,
)

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from sioc_core.noisy.layout import Layout
    from sioc_core.noisy.linearisation import Prepared
    from sioc_core.noisy.pair import Pair

    Array = NDArray[np.float64]

__all__ = ['General']

_TINY = float(np.finfo(float).tiny)


class General:
    """:class:`~sioc_core.noisy.linearisation.Linearisation` of any model.

    Parameters
    ----------
    points : Taylor or ClosedForm
        How the model is evaluated at a linearisation point.
    layout : Layout
    hard : float
        Weight of the whitened constraint rows (the weighting method).
    """

    def __init__(self, points: Taylor | ClosedForm, layout: Layout, hard: float) -> None:
        self.points = points
        self.model = points.model
        self.lay = layout
        self.hard = hard
        self.lambda_free = points.exact  # linear dynamics: the rows ignore λ̂
        self._convex_last: tuple[tuple[Pair, bytes, bytes, float], bool] | None = None
        n, c = layout.n, layout.c
        self._ident = np.zeros((n, c))  # the dynamics rows' ε_ξ', λ', θ columns
        self._ident[np.arange(n), np.arange(n)] = layout.sigma_x

    def prepare(self, y: Array, w: Array) -> Prepared | None:
        """What the point evaluator keeps of the pair."""
        return self.points.prepare(y, w)

    def evaluate(self, e: Pair) -> None:
        """``e.f`` (and ``e.point``) at the pair's linearisation point."""
        e.point = self.points.at(e.prep, e.y, e.w, e.dz, e.q, e.lam)
        e.f = e.point.f

    def setup(self, G: Array) -> None:
        """The entries of ``G`` that never change."""
        return None  # every λ row of G depends on the point

    @staticmethod
    def _pt(e: Pair) -> Point:
        if e.point is None:  # pragma: no cover - evaluate() always runs first
            msg = 'pair not linearised'
            raise RuntimeError(msg)
        return e.point

    def blocks(self, e: Pair, shift: Array, A: Array, G: Array, ms: int) -> None:
        """Stationarity, dynamics and ``G``'s λ rows (see the protocol)."""
        lay = self.lay
        n, m = lay.n, lay.m
        X, U, XI, LAM, TH = 0, n, n + m, 2 * n + m, 3 * n + m
        pt = self._pt(e)
        sx, su = lay.sigma_x, lay.sigma_u
        free = lay.free
        ox = -e.dz[:n] / sx  # (y − x̂)/σ_x
        ou = -e.dz[n:] / su
        if ms:  # stationarity, eq. (7)
            S = A[:m]  # every column written once (A is np.empty)
            S[:, X:U] = pt.Hux * sx
            S[:, U:XI] = pt.Huu * su
            S[:, XI:LAM] = 0.0
            S[:, LAM:TH] = pt.fu.T
            S[:, TH:-1] = pt.FuT[:, free]
            rhs = -(S[:, X:U] @ ox + S[:, U:XI] @ ou)
            rhs -= pt.FuT[:, lay.known] * lay.value
            S[:, -1] = rhs
            noise = np.sqrt(np.einsum('ij,ij->i', S[:, :XI], S[:, :XI]))
            whole = np.sqrt(np.einsum('ij,ij->i', S[:, :-1], S[:, :-1]))
            S *= (self.hard / np.maximum(noise, 1e-10 * whole + _TINY))[:, None]
        D = A[ms:ms + n]  # dynamics: x_{k+1} = f(x̂, û) + fx Δx + fu Δu
        D[:, X:U] = -pt.fx * sx
        D[:, U:XI] = -pt.fu * su
        D[:, XI:-1] = self._ident  # σ_x on the diagonal of the ε_ξ' columns, zeros after
        D[:, -1] = pt.fx @ (sx * ox) + pt.fu @ (su * ou)
        D *= (self.hard / np.sqrt(np.einsum('ij,ij->i', D[:, :LAM], D[:, :LAM])))[:, None]
        lam = slice(n, 2 * n)  # G rows of the prior's λ_k; columns as A's
        HxxS = pt.Hxx * sx
        HxuS = pt.Hux.T * su
        G[lam, X:U] = HxxS
        G[lam, U:XI] = HxuS
        G[lam, LAM:TH] = pt.fx.T
        G[lam, TH:-1] = pt.FxT[:, free]
        const = -(HxxS @ ox + HxuS @ ou)
        const -= pt.FxT[:, lay.known] * lay.value
        G[lam, -1] = const
        G[:n, -1] = -shift

    def f_meas(self, e: Pair) -> Array:
        """``f(y, w)`` (the prepared one when the points are Taylor's: the same call)."""
        if e.prep is not None:
            return e.prep.f0
        return np.asarray(self.model.f(e.y, e.w), dtype=float)

    def f_cov(self, e: Pair) -> Array:
        """Covariance of ``x_{k+1} − f(y_k, w_k)`` at the pair's point."""
        pt = self._pt(e)
        return transition_covariance(pt.fx, pt.fu, self.lay.sigma_x**2, self.lay.sigma_u**2)

    def costate(self, e: Pair, q: Array, lam: Array, off: Array) -> Array:
        """``λ_k`` of eq. (6) at the pair's linearisation."""
        n = self.lay.n
        pt = self._pt(e)
        return np.asarray(pt.FxT @ q + pt.fx.T @ lam + pt.Hxx @ off[:n] + pt.Hux.T @ off[n:],
                          dtype=float)

    def convex(self, e: Pair, q: Array, lam: Array, tol: float) -> bool:
        """``∂²H/∂u² ≻ 0`` at the pair.

        The last answer is kept: the estimator asks again at the same ``(e, q, λ)`` (the
        solve of the linearisation and of the record often agree), about a third of the
        calls on a UR5.
        """
        key = (e, q.tobytes(), lam.tobytes(), tol)
        last = self._convex_last
        if last is not None and last[0] == key:
            return last[1]
        ok = positive_definite(self.points.huu(e.prep, q, lam), tol)
        self._convex_last = (key, ok)
        return ok

    def lam_norms(self, e: Pair) -> tuple[float, float]:
        """``(‖fu‖, ‖Fu‖)`` at the pair."""
        pt = self._pt(e)
        return float(np.linalg.norm(pt.fu)), float(np.linalg.norm(pt.FuT))
