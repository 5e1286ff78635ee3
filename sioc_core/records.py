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
    steps_in_cycle : int
        Pairs the current (or, at an identification, the identifying) cycle holds.
    error_bound : float or None
        First-order bound on ``‖q̂ − q‖ / ‖q‖`` at the data's precision (declared, or read
        off the data: :meth:`sioc_core.certificate.CertificateRule.precision`): the bound
        the certificate's ``conditioning`` check compares with its tolerance and SIOC's
        ``estimator.max_error`` gates publication with. ``None`` when the method computes
        no such bound (every method but ``rows`` and ``paper``).
    certified : bool
        The data were checked against the model and the estimate is as accurate as the
        method's certificate states (every check passed): for the exact methods that of
        :mod:`sioc_core.certificate` (``error_bound`` times a safety factor within its
        tolerance), for ``noisy`` its own (``stats['rel_std']`` at most 0.025, among
        others: :mod:`sioc_core.noisy.estimator`).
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
    stats : mapping of str to float, or None
        The method's own decision statistics, by names that say what each is and that
        differ between methods (``stats_keys`` of the estimator class; the table of
        docs/comparison.md defines each); only those the step computed, ``None`` for none.
        The decision statistic (what the method compares with its threshold) comes first.
    """

    step: int
    action: Action
    dim: int | None
    identified: bool
    weights: Array | None
    steps_in_cycle: int
    error_bound: float | None = None
    certified: bool = False
    reason: str = ''
    std: Array | None = None
    covariance: Array | None = None
    change: int | None = None
    checks: Mapping[str, bool] | None = None
    stats: Mapping[str, float] | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready mapping (the ``sioc estimate --format jsonl`` record)."""
        return {
            'step': self.step,
            'action': self.action,
            'dim': self.dim,
            'identified': self.identified,
            'weights': _floats(self.weights),
            'steps_in_cycle': self.steps_in_cycle,
            'error_bound': _finite_or_none(self.error_bound),
            'certified': self.certified,
            'reason': self.reason,
            'std': _floats(self.std),
            'covariance': (None if self.covariance is None
                           else [[float(v) for v in row] for row in self.covariance]),
            'change': self.change,
            'checks': None if self.checks is None else dict(self.checks),
            'stats': (None if self.stats is None
                      else {k: _finite_or_none(v) for k, v in self.stats.items()}),
        }


def _floats(values: Array | None) -> list[float] | None:
    return None if values is None else [float(v) for v in values]


def _finite_or_none(value: float | None) -> float | None:
    """JSON has no ``inf``: infinite values become ``1e308``."""
    if value is None:
        return None
    return float(value) if math.isfinite(value) else 1e308
