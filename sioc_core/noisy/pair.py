"""One pair of the fixed-lag window: its data, linearisation point and post-step factor."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from sioc_core.noisy.point import Point, Prepared

    Array = NDArray[np.float64]

__all__ = ['Pair']


class Pair:
    """A measured pair ``(y, w)`` in the window.

    Attributes
    ----------
    y, w, yw : ndarray
        The measurement (``yw`` stacked).
    interior, start : bool
        ``u`` interior (eq. 18); the pair starts a sequence (no state or costate link).
    label : int
        The record's step label.
    prep : Prepared or None
        What the linearisation keeps of the pair (computed once at the measurement).
    dz, q, lam, meas : the linearisation point
        ``[Δx; Δu]`` from the measurement, ``q̂``, ``λ̂_{k+1}``; ``meas``: ``dz`` is 0.
    point : Point or None
        The model there (general models); ``f`` its ``f(x̂, û)``; ``f0`` ``f`` at the
        measurement (linear-quadratic models, once computed).
    Rb, elim, e2, dof : the factor after this pair
        ``[R | b]`` of the separator, the pair's eliminated rows, its innovation and dof.
    a2, adof : float, int
        The innovation as the pair arrived (the change test's).
    ident : bool
        It arrived with the estimate settled: its innovation is tested for a change.
    wt : ndarray (n + m,) or None
        Square roots of the robust loss's weights of its measurement rows (``None``: 1).
    """

    __slots__ = ('Rb', 'a2', 'adof', 'dof', 'dz', 'e2', 'elim', 'f', 'f0', 'ident',
                 'interior', 'label', 'lam', 'meas', 'point', 'prep', 'q', 'start', 'w', 'wt',
                 'y', 'yw')

    def __init__(self, y: Array, w: Array, interior: bool, start: bool, label: int,
                 prep: Prepared | None) -> None:
        self.y, self.w, self.interior, self.start, self.label = y, w, interior, start, label
        self.prep = prep
        self.yw = np.concatenate((y, w))
        self.dz = np.zeros(y.shape[0] + w.shape[0])  # linearisation point − measurement
        self.meas = True  # dz is 0: linearised at the measurement
        self.f0: Array | None = None
        self.q = np.zeros(0)  # q̂ of the linearisation
        self.lam = np.zeros(y.shape[0])  # λ̂_{k+1} of the linearisation
        self.point: Point | None = None
        self.Rb = np.zeros((0, 1))  # [R | b] after this pair
        self.elim = np.zeros((0, 0))
        self.f = np.zeros(y.shape[0])
        self.e2 = 0.0
        self.dof = 0
        self.a2 = 0.0
        self.adof = 0
        self.ident = False
        self.wt: Array | None = None  # robust loss: square-root weights of the measurements

    @property
    def R(self) -> Array:
        """The triangle ``R`` of ``[R | b]``."""
        return self.Rb[:, :-1]

    @property
    def b(self) -> Array:
        """The right-hand side ``b``."""
        return self.Rb[:, -1]

    def at(self, dz: Array, q: Array, lam: Array, meas: bool) -> None:
        """Set the linearisation point (the caller then evaluates the model there)."""
        self.dz, self.q, self.lam, self.meas = dz, q, lam, meas
