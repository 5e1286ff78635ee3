"""The estimators by ``estimator.method``: a plain mapping of names to classes.

Each class builds itself from a validated problem-file mapping with ``from_params``
(:meth:`sioc_core.base.EstimatorBase.from_params`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from sioc_core.baselines import BatchPMP, Jin2021, Molloy2020
from sioc_core.noisy import NoisyPMP
from sioc_core.robust import RobustSIOC
from sioc_core.sioc import SIOC

if TYPE_CHECKING:
    from sioc_core.base import EstimatorBase

__all__ = ['METHODS']

#: ``rows`` and ``paper`` are SIOC's two numerics (``SIOC.from_params`` reads the name).
METHODS: dict[str, type[EstimatorBase]] = {
    'rows': SIOC,
    'paper': SIOC,
    'robust': RobustSIOC,
    'molloy2020': Molloy2020,
    'jin2021': Jin2021,
    'batch': BatchPMP,
    'noisy': NoisyPMP,
}
