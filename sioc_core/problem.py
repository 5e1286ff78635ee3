"""The problem: a validated problem file as a model, a normalisation, a box and params.

The schema (every key, its default, the checks) is :mod:`sioc_core.schema`; this module
turns a validated mapping into the objects the estimators need, and builds the
estimator named by ``estimator.method`` (:data:`sioc_core.registry.METHODS`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from sioc_core.constraints import Box, Normalization
from sioc_core.errors import ConfigError, ModelError
from sioc_core.models import LinearModel, Model, load_model
from sioc_core.registry import METHODS
from sioc_core.schema import load_params, validate

if TYPE_CHECKING:
    from collections.abc import Mapping
    from pathlib import Path

    from numpy.typing import NDArray

    from sioc_core.base import EstimatorBase
    from sioc_core.schema import Key

    Array = NDArray[np.float64]

__all__ = ['Demo', 'Problem', 'load_problem', 'problem_from_params']


def _length(params: Mapping[str, Any], key: str, size: int, what: str) -> Array | None:
    value = params.get(key)
    if value is None:
        return None
    if value.shape[0] != size:
        raise ConfigError(key, f'expected {size} values ({what}), got {value.shape[0]}')
    return value


@dataclass(frozen=True)
class Demo:
    """The ``demo`` section: what ``simulate`` and the demo publisher generate."""

    q_true: Array
    x0: Array
    steps: int
    noise_std: float
    seed: int


@dataclass(frozen=True)
class Problem:
    """A validated problem file.

    Attributes
    ----------
    model : Model
        Dynamics and features.
    normalization : Normalization
    box : Box or None
        Control constraints (``None``: unconstrained).
    params : dict
        Every validated key (dotted names), defaults filled in.
    """

    model: Model
    normalization: Normalization
    box: Box | None
    params: dict[str, Any] = field(repr=False)

    @property
    def method(self) -> str:
        """``estimator.method``."""
        return str(self.params['estimator.method'])

    @property
    def linear(self) -> LinearModel | None:
        """The linear model, or ``None`` for a user model."""
        return self.model if isinstance(self.model, LinearModel) else None

    def estimator(self, method: str | None = None) -> EstimatorBase:
        """A fresh estimator for this problem (``method`` overrides ``estimator.method``)."""
        name = method or self.method
        cls = METHODS.get(name)
        if cls is None:
            raise ConfigError('estimator.method',
                              f"unknown method {name!r}; expected one of {', '.join(METHODS)}")
        params = self.params if method is None else {**self.params, 'estimator.method': name}
        return cls.from_params(self.model, self.normalization, self.box, params)

    def demo(self) -> Demo:
        """The ``demo`` section, checked against the model; :class:`ConfigError` if absent."""
        p = self.params
        q_true = p.get('demo.q_true')
        if q_true is None:
            raise ConfigError('demo.q_true', 'missing (required by simulate and the demo)')
        _length(p, 'demo.q_true', self.model.n_f, f'one per feature, n_f={self.model.n_f}')
        x0 = p.get('demo.x0')
        if x0 is None:
            raise ConfigError('demo.x0', 'missing (required by simulate and the demo)')
        _length(p, 'demo.x0', self.model.n, f'the state dimension n={self.model.n}')
        return Demo(q_true, x0, int(p['demo.steps']), float(p['demo.noise_std']),
                    int(p['demo.seed']))


def _model(p: Mapping[str, Any]) -> Model:
    spec = p.get('system.model')
    linear_keys = [k for k in ('system.n', 'system.m', 'system.A', 'system.B')
                   if p.get(k) is not None]
    if spec is not None:
        if linear_keys:
            raise ConfigError(linear_keys[0], 'give either system.model or n, m, A, B')
        kwargs = {k[len('system.params.'):]: v for k, v in p.items()
                  if k.startswith('system.params.')}
        try:
            return load_model(str(spec), kwargs)
        except ModelError as exc:
            raise ConfigError('system.model', str(exc)) from None
    for key in ('system.n', 'system.m', 'system.A', 'system.B'):
        if p.get(key) is None:
            raise ConfigError(key, 'missing (required unless system.model is given)')
    n, m = int(p['system.n']), int(p['system.m'])
    _length(p, 'system.A', n * n, f'row-major n*n, n={n}')
    _length(p, 'system.B', n * m, f'row-major n*m, n={n}, m={m}')
    return LinearModel(p['system.A'].reshape(n, n), p['system.B'].reshape(n, m),
                       p['features.kind'])


def problem_from_params(flat: Mapping[str, Any],
                        keys: Mapping[str, Key] | None = None) -> Problem:
    """Validate a flat parameter mapping (file or ROS node) into a :class:`Problem`.

    ``keys`` defaults to :data:`sioc_core.schema.KEYS`; a consumer passes its own on top.

    Raises
    ------
    ConfigError
        Naming the first bad key: wrong type or length, non-finite, out of range,
        unknown, or missing.
    """
    p = validate(flat, keys)
    model = _model(p)
    index, norm = p.get('normalization.index'), p.get('normalization.norm')
    if index is None and norm is None:
        raise ConfigError('normalization', 'missing: give normalization.index (with value) '
                                           'or normalization.norm')
    if index is not None and norm is not None:
        raise ConfigError('normalization.norm', 'give either normalization.index or .norm')
    if index is not None and index >= model.n_f:
        raise ConfigError('normalization.index',
                          f'out of range: q has {model.n_f} elements (0..{model.n_f - 1})')
    if index is not None and p['normalization.value'] == 0.0:
        raise ConfigError('normalization.value', 'must be non-zero')
    normalization = Normalization(index=index, value=float(p['normalization.value']),
                                  norm=norm)
    what = f'one per control, m={model.m}'
    u_min = _length(p, 'constraints.u_min', model.m, what)
    u_max = _length(p, 'constraints.u_max', model.m, what)
    if u_min is not None and u_max is not None and np.any(u_min >= u_max):
        raise ConfigError('constraints.u_max', 'every u_max must exceed its u_min')
    box = None
    if u_min is not None or u_max is not None:
        box = Box(u_min, u_max, float(p['constraints.tolerance']))
    return Problem(model, normalization, box, p)


def load_problem(path: str | Path, node_name: str | None = None,
                 keys: Mapping[str, Key] | None = None) -> Problem:
    """Read and validate a problem file; see :func:`problem_from_params`."""
    return problem_from_params(load_params(path, node_name), keys)
