"""The re-linearisation policy: when to re-filter the window, and when to undo it.

The constraints are bilinear (``Fx(x)ᵀq``): linearised at a poor point the information
of a pair is wrong. The window is re-filtered (:meth:`Window.relinearise`) whenever that
is predicted to move the estimate by more than ``relin`` of its std: the estimate's
distance from the window's linearisation in stds, times the contraction ``ρ`` the last
re-filters showed. A re-filter that fits worse at its own point (the profile residual up
by more than one std of its χ²) is undone.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Callable

    from numpy.typing import NDArray

    from sioc_core.noisy.layout import Layout
    from sioc_core.noisy.tuning import Tuning
    from sioc_core.noisy.window import Window

    Array = NDArray[np.float64]

__all__ = ['Converged', 'Relinearisation']

_TINY = float(np.finfo(float).tiny)


class Converged(NamedTuple):
    """Outcome of :meth:`Relinearisation.converge`.

    ``z``: the separator at the final linearisation; ``q_lin``: where new pairs are
    linearised; ``moved``: the predicted effect of a further re-filter (> 1: not
    converged).
    """

    z: Array
    q_lin: Array
    moved: float


class Relinearisation:
    """State of the policy: the observed contraction ``ρ`` and the last distance."""

    def __init__(self, layout: Layout, tuning: Tuning) -> None:
        self.lay, self.tun = layout, tuning
        self.rho = 1.0  # observed contraction of a re-filter (see moved)
        self.distance = 0.0

    def converge(self, window: Window, point_of: Callable[[Array, Array], Array],
                 q_lin: Array, *, settled: bool, identified: bool, s: float) -> Converged:
        """Re-filter ``window`` (Gauss–Newton) while that is predicted to matter.

        ``point_of`` gives the linearisation point of a factor ``(R, b)``; ``q_lin`` is
        the current one of new pairs.
        """
        z = point_of(window.Rb[:, :-1], window.Rb[:, -1])
        moved = self.moved(z, window, identified, s)
        refused = False
        for _ in range(self.tun.max_relin):
            if moved <= 1.0:
                break
            kept = window.snapshot()
            before = window.profile(q_lin)
            window.relinearise(z, settled)
            if window.profile(q_lin) > before + math.sqrt(2.0 * window.dof()):
                window.restore(kept)
                refused = True
                break
            z_new = point_of(window.Rb[:, :-1], window.Rb[:, -1])
            self.contraction(z, z_new, window, identified, s)
            z = z_new
            moved = self.moved(z, window, identified, s)
        # new pairs are linearised at the estimate, unless a re-filter there was refused
        q_lin = window.runs[-1].q if refused else self.lay.q_of(z)
        return Converged(z, q_lin, moved)

    def moved(self, z: Array, window: Window, identified: bool, s: float) -> float:
        """Predicted effect of re-filtering, in units of its threshold (> 1: re-filter).

        Identified: the largest Mahalanobis distance ``d`` (stds of ``θ̂``) of ``θ̂`` from
        the window's linearisation points, times ``ρ``, over ``relin``; or ``d`` over
        ``relin_max``, whichever is larger. Before: the largest relative change over
        ``relin_rel`` (the information is not yet a usable metric).
        """
        n, tun = self.lay.n, self.tun
        R = window.Rb[:, :-1]
        theta = z[2 * n:]
        lins = np.array([r.q[self.lay.free] for r in window.runs]) - theta
        if not identified or R.shape[0] <= 2 * n:
            big = float(np.sqrt(np.max(np.einsum('ij,ij->i', lins, lins))))
            self.distance = 0.0
            return big / (tun.relin_rel * max(float(np.linalg.norm(theta)), _TINY))
        d = lins @ R[2 * n:, 2 * n:].T
        self.distance = float(np.sqrt(np.max(np.einsum('ij,ij->i', d, d)))) / s
        return max(self.rho * self.distance / tun.relin, self.distance / tun.relin_max)

    def contraction(self, z: Array, z_new: Array, window: Window, identified: bool,
                    s: float) -> None:
        """Update ``ρ`` from a re-filter that moved ``θ̂`` from ``z`` to ``z_new``."""
        n = self.lay.n
        R = window.Rb[:, :-1]
        if not identified or self.distance <= 0.05 or R.shape[0] <= 2 * n:
            return
        d = (z_new[2 * n:] - z[2 * n:]) @ R[2 * n:, 2 * n:].T
        ratio = float(np.linalg.norm(d)) / s / self.distance
        self.rho = min(max(ratio, 0.5 * self.rho, self.tun.rho_min), 1.0 / self.tun.rho_min)
