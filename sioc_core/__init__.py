"""sioc_core: Sequential Inverse Optimal Control (Cao, Luo, Quan, CoDIT 2023), numpy/scipy only."""

from sioc_core.base import EstimatorBase
from sioc_core.constraints import Box, Normalization
from sioc_core.errors import ConfigError, ModelError, SiocError
from sioc_core.models import FunctionModel, LinearModel, Model, load_model
from sioc_core.online import OnlineEstimator, batch
from sioc_core.records import Estimate
from sioc_core.sioc import SIOC

__all__ = [
    'SIOC',
    'Box',
    'ConfigError',
    'Estimate',
    'EstimatorBase',
    'FunctionModel',
    'LinearModel',
    'Model',
    'ModelError',
    'Normalization',
    'OnlineEstimator',
    'SiocError',
    'batch',
    'load_model',
]
__version__ = '0.1.0'
