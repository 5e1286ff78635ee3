"""The estimator's settling rules: where to linearise and when the mode is global.

A mixin of :class:`~sioc_core.noisy.NoisyPMP` (its state is the estimator's): the
linearisation point, the convexity of ``∂²H/∂u²``, the global-mode check before settling
and at an alarm (:mod:`~sioc_core.noisy.modes`) and the certificate's ray check.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Literal

import numpy as np
from scipy import special

from sioc_core.noisy.change import misdeclared
from sioc_core.noisy.modes import best_mode, ray_check
from sioc_core.noisy.srif import solve as srif_solve
from sioc_core.noisy.srif import solve_regularised
from sioc_core.noisy.summary import Fit
from sioc_core.noisy.summary import covariance as q_covariance
from sioc_core.noisy.summary import estimate as fit_at

if TYPE_CHECKING:
    from collections import deque

    from numpy.typing import NDArray

    from sioc_core.models import Model
    from sioc_core.noisy.layout import Layout
    from sioc_core.noisy.linearisation import Linearisation
    from sioc_core.noisy.pair import Pair
    from sioc_core.noisy.relinearise import Relinearisation
    from sioc_core.noisy.tuning import Tuning
    from sioc_core.noisy.window import Window

    Array = NDArray[np.float64]

__all__ = ['Settling']


class Settling:
    """Where to linearise, and settling (or an alarm) only on the global mode."""

    window: Window
    layout: Layout
    tuning: Tuning
    lin: Linearisation
    model: Model
    scale: Literal['given', 'estimate']
    s: float
    k: int
    n: int
    rss: float
    dof: int
    _weak: tuple[Array, NDArray[np.intp]]
    _settled: bool
    _settled_at: int | None
    _misdeclared: float | None
    _recent: deque[float]
    _chi2_median: float
    _next_check: int
    _ray_ok_until: int
    _a2: tuple[float, int]
    _z_lin: Array
    _q_lin: Array
    policy: Relinearisation
    _identified: bool
    _started: int
    _rebuilt: int

    @property
    def kept(self) -> int:
        """Raw pairs held in the window (``tuning.window``; ``window_max`` unsettled)."""
        return len(self.window)

    @property
    def R(self) -> Array:
        """Square-root information of the separator (r, c); read only."""
        return self.window.Rb[:, :-1]

    @property
    def b(self) -> Array:
        """Its right-hand side (r,); read only."""
        return self.window.Rb[:, -1]

    def _solve_lin(self, R: Array, b: Array) -> Array:
        """The estimate under the weak prior on ``θ`` of :func:`_weak_prior`."""
        return solve_regularised(R, b, *self._weak)

    def _point_of(self, R: Array, b: Array) -> Array:
        """Where to linearise: the estimate once settled and convex, else :meth:`_solve_lin`."""
        if self._settled:
            z = srif_solve(R, b)
            if z is not None and self._convex(z):
                return z
        return self._solve_lin(R, b)

    def _leave_window(self, z: Array, moved: float) -> tuple[Array, float]:
        """Marginalise the window's oldest pairs; re-linearise the prior when it drifted.

        Unsettled the window keeps ``window_max`` pairs; settled (linear models) pairs
        leave it ``tuning.lag`` at a time after one more re-filter, so each enters the
        prior linearised at its values smoothed by at least ``tuning.window`` later pairs
        (at its filtered value, the noise left in its Jacobians biases ``q̂`` pair after
        pair). The kept history is re-linearised at the estimate when that is more than
        ``relin_prior`` stds from it (at most every ``max(window, history/2)`` pairs:
        amortised, at most about two pair-steps per pair). Returns ``(z, moved)``.
        """
        tun, win = self.tuning, self.window
        keep = tun.window if self._settled else tun.window_max
        if self._settled and self.lin.lambda_free and tun.lag:
            if len(win) >= keep + tun.lag:
                win.relinearise(z, settled=True)
                z, moved = self._converge(settled=True, identified=self._identified)
                win.marginalise_oldest(keep)
        else:
            win.marginalise_oldest(keep)
        spacing = max(tun.window, len(win.history) // 2)
        if (self._settled and self._identified and self.k - self._started > tun.window
                and self.k - self._rebuilt >= spacing
                and win.drift_of(z[2 * self.n:], self.s) > tun.relin_prior):
            self._rebuilt = self.k
            win.rebuild(z, keep)  # the prior re-linearised at the estimate
            z, moved = self._converge(settled=True, identified=True)
        return z, moved

    def _converge(self, *, settled: bool, identified: bool) -> tuple[Array, float]:
        """The policy's re-filters (:meth:`Relinearisation.converge`); ``(z, moved)``."""
        z, self._q_lin, moved = self.policy.converge(
            self.window, self._point_of, self._q_lin, settled=settled,
            identified=identified, s=self.s)
        self._z_lin = z
        return z, moved

    def _convex(self, z: Array) -> bool:
        """``∂²H/∂u² ≻ 0`` at the newest pair for ``q(z)``.

        Then the stationarity (eq. 7) determines ``u``; weights where it fails (a control
        weight 0) explain any control.
        """
        win = self.window
        if not win.pairs:
            return True
        return self.lin.convex(win.pairs[-1], self.layout.q_of(z), z[self.n:2 * self.n],
                               self.tuning.convex)

    def _check_mode(self, fit: Fit, change: int | None, e: Pair
                    ) -> tuple[Fit | None, bool, int | None]:
        """Settle, or raise an alarm, only on the global mode (:mod:`~sioc_core.noisy.modes`).

        Before the first settling and at an alarm, at most once a window: the window is
        refitted from the estimate and the flat start and the lower cost kept; it settles
        there if its cost is consistent with the noise and the scale ray is as curved as
        its std says; an alarm stands only if that single ``q`` is inconsistent too, and
        not if the pairs before the change point are (the noise is misdeclared). Returns
        ``(fit, consistent, change)``; ``fit`` ``None``: degenerate.
        """
        tun = self.tuning
        if not self.lin.lambda_free:  # general models: settle on the std, alarms stand
            if fit.rel <= tun.settle and self._settled_at is None:
                self._settled_at = self.k
            return fit, True, change
        if change is None and not (self._settled_at is None and fit.rel <= tun.settle):
            return fit, True, None
        if change is None and self.k < self._next_check:
            return fit, False, None  # checked a moment ago: wait before settling
        z, consistent = self._global_mode(fit.z)
        new = None if z is None else fit_at(z, self.R, self.layout, self.s,
                                                      self.model, e)
        if new is None or not self._convex(new.z):
            return None, False, None
        if change is not None and not consistent:
            factor = None if self.scale != 'given' else misdeclared(
                self.window.pairs, change, a2=self._a2[0], adof=self._a2[1], s=self.s,
                level=tun.cert_chi2, factor=tun.misdeclared)
            if factor is None:
                return new, False, change
            self._misdeclared = factor
        if consistent and new.rel <= tun.settle:
            consistent = self._ray(new)
        return new, consistent, None

    def _global_mode(self, z: Array) -> tuple[Array | None, bool]:
        """The window refitted from ``z`` and from the flat start, the lower cost kept.

        Returns its ``z`` (``None``: singular) and whether its cost is consistent with the
        noise (``χ²`` of the window's dof at level ``tuning.mode_p``).
        """
        self._next_check = self.k + self.tuning.window
        mode = best_mode(self.window, (self.layout.q_of(z), self.layout.q0.copy()),
                         self._solve_lin, self.tuning.mode_passes)
        self._z_lin, self._q_lin = mode.z, self.layout.q_of(mode.z)
        dof, s = self.window.dof(), self.s * (self._misdeclared or 1.0)
        ok = bool(special.chdtrc(dof, mode.cost / (s * s)) >= self.tuning.mode_p)
        if not ok and self.scale == 'given':
            found = self._dynamics_factor()  # the noise the dynamics show, q-free
            s = self.s * found
            if (found >= max(self.tuning.misdeclared, self._misdeclared or 0.0)
                    and special.chdtrc(dof, mode.cost / (s * s)) >= self.tuning.mode_p):
                self._misdeclared, ok = found, True  # the noise's level, not a wrong mode
        return srif_solve(self.R, self.b), ok

    def _dynamics_factor(self) -> float:
        """The noise level the recent pairs' dynamics show, in units of the declared.

        ``sqrt(median d² / median χ²_n)`` of the recent whitened offsets
        ``x_{k+1} − f(y_k, w_k)`` (the jump test's): it does not depend on ``q``, so a
        wrong mode cannot pass for a misdeclared noise; 1 until ``tuning.window`` are known.
        """
        recent = self._recent
        if len(recent) < (recent.maxlen or 0):
            return 1.0
        return math.sqrt(float(np.median(recent)) / self._chi2_median)

    def _ray(self, fit: Fit) -> bool:
        """:func:`~sioc_core.noisy.modes.ray_check` at ``fit``; a pass holds for a window."""
        C = q_covariance(self.R, self.layout, self.s)  # (the internal chart)
        ok = C is not None and ray_check(self.window, fit.q_z, C[self.layout.free_ix], self.s)
        self._ray_ok_until = self.k + self.tuning.window if ok else self.k
        return ok
