r"""Which controls are on a bound of the box (eq. 18), and the interior runs they leave.

A control on a bound has no stationarity condition, and on data of a clipped controller
no costate equation across it either, so every method that uses the PMP conditions drops
such pairs. On exact data "on the bound" means within the box's tolerance
(:class:`~sioc_core.constraints.Box`). On noisy data a clipped control is observed as the
bound plus noise, so a component counts as active within

    margin = max(tolerance, WIDTH · s · σ_u)

of its bound (``s``: a noise scale factor, 1 unless estimated): :func:`margin`, used with
:meth:`Box.interior <sioc_core.constraints.Box.interior>` per pair or :func:`active_steps`
per run. One width for the noisy estimator and the Cramér–Rao bound, so both work on the
same pairs; why 5 σ_u: docs/noise.md ("Controls on a bound").
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import ArrayLike, NDArray

    from sioc_core.constraints import Box

    Array = NDArray[np.float64]

__all__ = ['WIDTH', 'active_steps', 'interior_runs', 'margin']

#: A noisy control within this many σ_u of a bound is active.
WIDTH = 5.0


def margin(box: Box, sigma_u: ArrayLike | None = None, scale: float = 1.0) -> Array:
    """Per-component distance to a bound within which a control is active, shape (m,) or ().

    ``max(box.tolerance, WIDTH · scale · σ_u)``; the tolerance alone without ``sigma_u``.
    """
    if sigma_u is None:
        return np.asarray(box.tolerance, dtype=float)
    return np.asarray(np.maximum(box.tolerance,
                                 WIDTH * scale * np.asarray(sigma_u, dtype=float)), dtype=float)


def active_steps(us: ArrayLike, box: Box | None, sigma_u: ArrayLike | None = None,
                 scale: float = 1.0) -> NDArray[np.bool_]:
    """``True`` where a control is on a bound (:func:`margin`), shape (K,).

    Parameters
    ----------
    us : array_like (K, m)
        Controls (clean or measured).
    box : Box or None
        ``None``: no control is active.
    sigma_u : array_like (m,), optional
        Noise stds of the controls; without them the box's tolerance alone.
    scale : float
        Factor on ``sigma_u`` (an estimated noise scale).
    """
    ua = np.asarray(us, dtype=float)
    if box is None:
        return np.zeros(ua.shape[0], dtype=bool)
    return box.on_bound(ua, margin(box, sigma_u, scale))


def interior_runs(n_steps: int, interior: ArrayLike | None = None,
                  steps: ArrayLike | None = None) -> list[tuple[int, int]]:
    """Maximal runs ``[start, stop)`` of interior, consecutive steps.

    Parameters
    ----------
    n_steps : int
        Number of pairs.
    interior : array_like of bool (n_steps,), optional
        ``True`` where the control is inside the box (default: every step).
    steps : array_like of int (n_steps,), optional
        Step labels; a jump of more than one starts a new run (a missing step).
    """
    ok = np.ones(n_steps, dtype=bool) if interior is None else np.asarray(interior, bool)
    labels = np.arange(n_steps) if steps is None else np.asarray(steps, dtype=np.int64)
    runs: list[tuple[int, int]] = []
    start: int | None = None
    for k in range(n_steps):
        follows = k > 0 and labels[k] == labels[k - 1] + 1
        if start is not None and (not ok[k] or not follows):
            runs.append((start, k))
            start = None
        if ok[k] and start is None:
            start = k
    if start is not None:
        runs.append((start, n_steps))
    return runs
