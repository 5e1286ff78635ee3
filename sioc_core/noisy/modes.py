"""The global-mode check: Gauss–Newton over the window from several starts, lowest cost wins.

Before the estimate settles the pairs are linearised at their measurements, whose fixed
point is not the likelihood's: on short or poorly excited data it can drift to a wrong
mode (typically every weight but the known one near 0) with a small local std. The cost of
a candidate is the window's negative log-likelihood after Gauss–Newton at the smoothed
points (the settled linearisation), which is the likelihood's own descent; a wrong mode
shows as a cost far above the dof.
"""

from __future__ import annotations

import math
from collections import deque
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from sioc_core.noisy.srif import conditional
from sioc_core.noisy.window import Run

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

    from numpy.typing import NDArray

    from sioc_core.noisy.window import Snapshot, Window

    Array = NDArray[np.float64]

__all__ = ['Mode', 'best_mode', 'fit_from', 'profile_cost', 'ray_check']


class Mode(NamedTuple):
    """A converged candidate: window cost (sum of squared whitened residuals) and ``z``."""

    cost: float
    z: Array


def _cost(window: Window, z: Array) -> float:
    Rb = window.Rb
    resid = Rb[:, :-1] @ z - Rb[:, -1]
    return sum(e.e2 for e in window.pairs) + float(resid @ resid)


def fit_from(window: Window, q: Array, solve: Callable[[Array, Array], Array],
             passes: int) -> Mode:
    """Gauss–Newton over the window's pairs from the weights ``q`` (settled passes)."""
    lay = window.lay
    zero = np.zeros(lay.n + lay.m)
    window.runs = deque([Run(q, len(window.pairs))])
    for e in window.pairs:
        window.set_point(e, zero, q, np.zeros(lay.n), meas=True)
    window.chain()
    # the pairs and costates optimal for q (θ fixed), then Gauss–Newton from there
    z = np.zeros(lay.c)
    z[2 * lay.n:] = q[lay.free]
    z[:2 * lay.n] = conditional(window.Rb[:, :-1], window.Rb[:, -1], z, 0, 2 * lay.n)
    window.relinearise(z, settled=True)
    z = solve(window.Rb[:, :-1], window.Rb[:, -1])
    best = Mode(_cost(window, z), z)
    for _ in range(passes):
        window.relinearise(z, settled=True)
        z = solve(window.Rb[:, :-1], window.Rb[:, -1])
        cost = _cost(window, z)
        if cost > best.cost * (1.0 + 1e-9) and _ > 0:
            break
        best = Mode(cost, z)
    return best


def best_mode(window: Window, starts: Sequence[Array], solve: Callable[[Array, Array], Array],
              passes: int) -> Mode:
    """The lowest-cost of :func:`fit_from` over ``starts``; the window is left fitted there."""
    best: tuple[Mode, Snapshot] | None = None
    for q in starts:
        mode = fit_from(window, q, solve, passes)
        if best is None or mode.cost < best[0].cost:
            best = (mode, window.snapshot())
    if best is None:  # pragma: no cover - callers give starts
        msg = 'no start'
        raise ValueError(msg)
    window.restore(best[1])
    return best[0]


def profile_cost(window: Window, q: Array) -> float:
    """The window's cost with the weights fixed at ``q`` (twice the profile likelihood).

    The pairs and costates are optimal for ``q``: the pairs linearised at their
    measurements, which for linear dynamics and quadratic features is exact (the
    constraints are linear given ``q``), for other models first order. The window is left
    as it was.
    """
    lay = window.lay
    kept = window.snapshot()
    zero = np.zeros(lay.n + lay.m)
    window.runs = deque([Run(q, len(window.pairs))])
    for e in window.pairs:
        window.set_point(e, zero, q, np.zeros(lay.n), meas=True)
    window.chain()
    cost = window.profile(q)
    window.restore(kept)
    return cost


def ray_check(window: Window, q: Array, C_theta: Array, s: float, reach: float = 3.0) -> bool:
    """Whether the likelihood along the scale ray ``θ̂ (1 ± δ)`` is as curved as ``C`` says.

    ``δ`` is ``reach`` stds of ``θ̂`` along its own direction; the profile cost there must
    rise by at least a quarter of the ``reach²`` the Gaussian predicts. A wrong mode with
    every free weight near 0 has a tiny local std but a flat profile along the ray.
    """
    free = window.lay.free
    theta = q[free]
    size = float(np.linalg.norm(theta))
    if size == 0.0:
        return False
    unit = theta / size
    sd = math.sqrt(max(float(unit @ C_theta @ unit), 0.0))
    if sd == 0.0:
        return True
    base = profile_cost(window, q)
    for sign in (-1.0, 1.0):
        scale = 1.0 + sign * reach * sd / size
        if scale <= 0.0:
            continue
        qq = q.copy()
        qq[free] = theta * scale
        if (profile_cost(window, qq) - base) / (s * s) < 0.25 * reach * reach:
            return False
    return True
