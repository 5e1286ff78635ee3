"""The record every online estimator returns per pair: :class:`Estimate`."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Literal, NamedTuple

if TYPE_CHECKING:
    from collections.abc import Mapping

    import numpy as np
    from numpy.typing import NDArray

    Array = NDArray[np.float64]

__all__ = ['Action', 'Estimate']

#: The branch of eq. (18) a step took.
Action = Literal['intersect', 'reinit', 'skip']


class Estimate(NamedTuple):
    """What one ``update`` produced.

    Attributes
    ----------
    step : int
        Index of the pair.
    action : {'intersect', 'reinit', 'skip'}
        The branch of eq. (18) taken.
    dim : int or None
        Dimension of the remaining solution space of ``s = [λ; q]`` after this step
        (each method documents its own); ``None`` when the current cycle holds no
        constraint yet (first pair, reinit, skip).
    identified : bool
        True on a step that produced a new estimate.
    weights : ndarray (n_f,) or None
        Latest identified ``q̂`` (``None`` before the first identification); read only.
    gap : float or None
        The method's decision statistic; for SIOC ``σ_{N-1}/σ_N`` when ``dim == 1``.
    steps_in_cycle : int
        Pairs the current (or, at an identification, the identifying) cycle holds.
    residual : float or None
        How far the best ``s`` is from satisfying the cycle's constraints.
    error_bound : float or None
        First-order bound on ``‖q̂ − q‖ / ‖q‖`` at the data's precision (declared, or
        read off the data: :meth:`sioc_core.certificate.CertificateRule.precision`).
    certified : bool
        The data were checked against the model and the estimate is within its stated
        ``error_bound`` (every check of :mod:`sioc_core.certificate` passed).
    reason : str
        Why the step went the way it did, for logs; on an identification
        ``identified, certified`` or ``identified, not certified: <first failed check>``;
        a pair off the dynamics starts with ``off the dynamics``.
    std : ndarray (n_f,) or None
        Standard errors of ``weights`` (0 for a known element); read only. ``None``
        when the method gives no uncertainty.
    covariance : ndarray (n_f, n_f) or None
        Covariance of ``weights``; read only.
    change : int or None
        On the record where the method detected that the weights changed: the step its
        estimate restarted from (``None`` otherwise).
    checks : mapping of str to bool, or None
        On an identification: every check of the certificate
        (:data:`sioc_core.certificate.CHECKS`) → passed; ``reason`` names the first
        that failed. ``None`` on other records.
    """

    step: int
    action: Action
    dim: int | None
    identified: bool
    weights: Array | None
    gap: float | None
    steps_in_cycle: int
    residual: float | None = None
    error_bound: float | None = None
    certified: bool = False
    reason: str = ''
    std: Array | None = None
    covariance: Array | None = None
    change: int | None = None
    checks: Mapping[str, bool] | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready mapping (the ``sioc estimate --format jsonl`` record)."""
        return {
            'step': self.step,
            'action': self.action,
            'dim': self.dim,
            'identified': self.identified,
            'weights': _floats(self.weights),
            'gap': _finite_or_none(self.gap),
            'steps_in_cycle': self.steps_in_cycle,
            'residual': _finite_or_none(self.residual),
            'error_bound': _finite_or_none(self.error_bound),
            'certified': self.certified,
            'reason': self.reason,
            'std': _floats(self.std),
            'covariance': (None if self.covariance is None
                           else [[float(v) for v in row] for row in self.covariance]),
            'change': self.change,
            'checks': None if self.checks is None else dict(self.checks),
        }


def _floats(values: Array | None) -> list[float] | None:
    return None if values is None else [float(v) for v in values]


def _finite_or_none(value: float | None) -> float | None:
    """JSON has no ``inf``: infinite values become ``1e308``."""
    if value is None:
        return None
    return float(value) if math.isfinite(value) else 1e308
