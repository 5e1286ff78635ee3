"""Control constraints (eq. 18) and the normalisation of ``q`` (eq. 17)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from sioc_core.errors import SiocError
from sioc_core.linalg import EPS

if TYPE_CHECKING:
    from numpy.typing import NDArray

    Array = NDArray[np.float64]

__all__ = ['Box', 'Normalization']


@dataclass(frozen=True)
class Box:
    """Control box ``u_min ≤ u ≤ u_max``; either side, or any component, may be absent.

    Parameters
    ----------
    u_min, u_max : array_like or None
        Bounds per component; ``None`` (or ``∓inf`` entries) means unbounded.
    tolerance : float
        A control within ``tolerance`` of a bound counts as on the bound (active),
        so a control clipped to the bound up to rounding is never taken as interior.
    """

    u_min: Array | None = None
    u_max: Array | None = None
    tolerance: float = 1e-9

    def interior(self, u: Array, margin: Array | float | None = None) -> bool:
        """``u ∈ int(U)``: inside every given bound by more than ``margin``.

        ``margin`` (scalar or per component) defaults to the tolerance; noisy data use
        :func:`sioc_core.active.margin`.
        """
        within = self.tolerance if margin is None else margin
        if self.u_min is not None and np.any(u <= self.u_min + within):
            return False
        return not (self.u_max is not None and np.any(u >= self.u_max - within))

    def on_bound(self, us: Array, margin: Array | float | None = None) -> NDArray[np.bool_]:
        """Per row of ``us`` (K, m): ``True`` where :meth:`interior` is not (vectorised)."""
        within = self.tolerance if margin is None else margin
        out = np.zeros(us.shape[0], dtype=bool)
        if self.u_min is not None:
            out |= np.any(us <= self.u_min + within, axis=1)
        if self.u_max is not None:
            out |= np.any(us >= self.u_max - within, axis=1)
        return out


@dataclass(frozen=True)
class Normalization:
    """How the scale of ``q`` is fixed (eq. 17).

    Either a known element, ``q[index] = value`` (the paper's simulations), or a
    known norm ``‖q‖ = norm`` (the paper's text) with the sign chosen so that the
    stage cost ``q̂ᵀF(x_k, u_k)`` is non-negative.
    """

    index: int | None = None
    value: float = 1.0
    norm: float | None = None

    def __post_init__(self) -> None:
        if (self.index is None) == (self.norm is None):
            msg = 'give exactly one of index (with value) or norm'
            raise ValueError(msg)
        if self.norm is not None and not self.norm > 0.0:
            msg = f'norm must be positive, got {self.norm}'
            raise ValueError(msg)
        if self.index is not None and self.value == 0.0:
            msg = 'value of the known element must be non-zero'
            raise ValueError(msg)

    def check(self, n_f: int) -> None:
        """Raise :class:`~sioc_core.errors.SiocError` unless the known element is one of ``n_f``."""
        if self.index is not None and not 0 <= self.index < n_f:
            msg = (f'normalization index {self.index} out of range: q has {n_f} elements '
                   f'(0..{n_f - 1})')
            raise SiocError(msg)

    def apply(self, v: Array, features: Array) -> Array | None:
        """Scale the q-part ``v`` of a null vector; ``None`` if it cannot be normalised."""
        scale = float(np.max(np.abs(v)))
        if scale == 0.0:
            return None
        if self.index is not None:
            pivot = float(v[self.index])
            if abs(pivot) <= 1e3 * EPS * scale:
                return None  # the known element is zero in this direction
            scaled: Array = v * (self.value / pivot)
            return scaled
        norm = float(self.norm or 0.0)  # set: exactly one of index and norm is given
        q: Array = v * (norm / float(np.linalg.norm(v)))  # a_p of eq. (17)
        cost = float(q @ features)
        if cost < 0.0 or (cost == 0.0 and q[np.argmax(np.abs(q))] < 0.0):
            q = -q  # eq. (17): C(x_k, u_k, q̂) ≥ 0
        return q

    def jacobian(self, v: Array, q: Array) -> Array:
        """``∂q̂/∂v`` (n_f, n_f) at the q-part ``v`` of a null vector and its ``q̂``."""
        size = v.shape[0]
        if self.index is not None:
            # q̂ = v · value / v_i  →  ∂q̂ = (value / v_i)(I − q̂ e_iᵀ / value)
            e_i = np.zeros(size)
            e_i[self.index] = 1.0
            jac: Array = ((np.eye(size) - np.outer(q, e_i) / self.value)
                          * (self.value / float(v[self.index])))
            return jac
        # q̂ = ± norm · v / ‖v‖  →  ∂q̂ = ± (norm / ‖v‖)(I − û ûᵀ), û = q̂ / norm
        norm = float(self.norm or 0.0)
        unit = q / norm
        scale = norm / float(np.linalg.norm(v)) * float(np.sign(q @ v) or 1.0)
        jac = (np.eye(size) - np.outer(unit, unit)) * scale
        return jac
