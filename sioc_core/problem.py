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
from sioc_core.errors import ConfigError, ModelError, SiocError
from sioc_core.models import LinearModel, Model, load_model
from sioc_core.noise_model import Noise, noise_from_params
from sioc_core.registry import METHODS
from sioc_core.schema import load_params, validate

if TYPE_CHECKING:
    from collections.abc import Mapping
    from pathlib import Path

    from numpy.typing import NDArray

    from sioc_core.base import EstimatorBase
    from sioc_core.schema import Key

    Array = NDArray[np.float64]

__all__ = ['Demo', 'Noise', 'Problem', 'load_problem', 'problem_from_params']


def _length(params: Mapping[str, Any], key: str, size: int, what: str) -> Array | None:
    value: Array | None = params.get(key)
    if value is None:
        return None
    if value.shape[0] != size:
        raise ConfigError(key, f'expected {size} values ({what}), got {value.shape[0]}')
    return value


@dataclass(frozen=True)
class Demo:
    """The ``demo`` section: what ``simulate`` and the demo publisher generate.

    ``q_switch`` (n_f,) and ``switch_step``: from the pair ``switch_step`` on (0-based,
    counted over the whole run) the data are optimal for ``q_switch`` instead of
    ``q_true``; both ``None`` when the weights never change.
    """

    q_true: Array
    x0: Array
    steps: int
    noise_std: float
    seed: int
    q_switch: Array | None = None
    switch_step: int | None = None

    def weights_at(self, k: int) -> Array:
        """The true weights of pair ``k``."""
        if self.q_switch is not None and self.switch_step is not None and k >= self.switch_step:
            return self.q_switch
        return self.q_true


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
    noise : Noise or None
        The measurement noise, when the file has a ``noise`` section.
    """

    model: Model
    normalization: Normalization
    box: Box | None
    params: dict[str, Any] = field(repr=False)
    noise: Noise | None = None

    @property
    def method(self) -> str:
        """``estimator.method``; when not given, ``noisy`` with a noise section, else ``rows``."""
        given = self.params.get('estimator.method')
        if given is not None:
            return str(given)
        return 'noisy' if self.noise is not None else 'rows'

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
        params = {**self.params, 'estimator.method': name}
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
        q_switch, switch_step = p.get('demo.q_switch'), p.get('demo.switch_step')
        if (q_switch is None) != (switch_step is None):
            given, missing = (('demo.q_switch', 'demo.switch_step') if switch_step is None
                              else ('demo.switch_step', 'demo.q_switch'))
            raise ConfigError(missing, f'missing ({given} is given: the weights switch to '
                                       'demo.q_switch at pair demo.switch_step)')
        _length(p, 'demo.q_switch', self.model.n_f, f'one per feature, n_f={self.model.n_f}')
        return Demo(q_true, x0, int(p['demo.steps']), float(p['demo.noise_std']),
                    int(p['demo.seed']), q_switch,
                    None if switch_step is None else int(switch_step))


#: Keys that only a URDF model reads.
URDF_KEYS = ('system.dt', 'system.integrator', 'features.q_ref', 'features.frame',
             'features.target')


def _urdf_model(p: Mapping[str, Any]) -> Model:
    """The :class:`~sioc_core.robots.URDFModel` of ``system.urdf``; errors name their key."""
    from sioc_core import robots  # noqa: PLC0415 - imports Pinocchio on use

    others = [k for k in ('system.model', 'system.A', 'system.B') if p.get(k) is not None]
    if others:
        raise ConfigError(others[0], 'give either system.urdf or system.model or A, B')
    if p.get('system.dt') is None:
        raise ConfigError('system.dt', 'missing (required with system.urdf)')
    kind = p.get('features.kind') or 'joint_quadratic'
    if kind != 'joint_quadratic':
        raise ConfigError('features.kind', f'{kind!r} is for a linear system; a URDF model '
                                           'has joint_quadratic features')
    urdf, dt = str(p['system.urdf']), float(p['system.dt'])
    integrator = str(p.get('system.integrator') or 'euler')
    try:
        base = robots.URDFModel(urdf, dt, integrator)
    except ModelError as exc:
        raise ConfigError('system.urdf', str(exc)) from None
    for key, derived, what in (('system.n', base.n, '2 nv, x = [q; v]'),
                               ('system.m', base.m, 'nv, u = tau')):
        given = p.get(key)
        if given is not None and int(given) != derived:
            raise ConfigError(key, f'{given} does not match {urdf}: {derived} ({what}, '
                                   f'nv={base.nv})')
    q_ref = _length(p, 'features.q_ref', base.nv, f'one per joint, nv={base.nv}')
    frame, target = p.get('features.frame'), p.get('features.target')
    if frame is None and target is None:
        return base if q_ref is None else robots.URDFModel(urdf, dt, integrator, q_ref)
    if frame is None:
        raise ConfigError('features.frame', 'missing (features.target is given)')
    if target is None:
        raise ConfigError('features.target', 'missing (features.frame is given)')
    _length(p, 'features.target', 3, 'a point x, y, z')
    try:
        return robots.URDFModel(urdf, dt, integrator, q_ref, str(frame), target)
    except ModelError as exc:  # what is left to fail: the frame's name
        raise ConfigError('features.frame', str(exc)) from None


def _model(p: Mapping[str, Any]) -> Model:
    if p.get('system.urdf') is not None:
        return _urdf_model(p)
    for key in URDF_KEYS:
        if p.get(key) is not None:
            raise ConfigError(key, 'only with system.urdf')
    if p.get('features.kind') == 'joint_quadratic':
        raise ConfigError('features.kind', 'joint_quadratic needs system.urdf')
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
            raise ConfigError(key, 'missing (required unless system.model or system.urdf '
                                   'is given)')
    n, m = int(p['system.n']), int(p['system.m'])
    _length(p, 'system.A', n * n, f'row-major n*n, n={n}')
    _length(p, 'system.B', n * m, f'row-major n*m, n={n}, m={m}')
    return LinearModel(p['system.A'].reshape(n, n), p['system.B'].reshape(n, m),
                       p['features.kind'] or 'diagonal')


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
    if index is not None and p['normalization.value'] == 0.0:
        raise ConfigError('normalization.value', 'must be non-zero')
    normalization = Normalization(index=index, value=float(p['normalization.value']),
                                  norm=norm)
    try:
        normalization.check(model.n_f)
    except SiocError as exc:
        raise ConfigError('normalization.index', str(exc)) from None
    what = f'one per control, m={model.m}'
    u_min = _length(p, 'constraints.u_min', model.m, what)
    u_max = _length(p, 'constraints.u_max', model.m, what)
    if u_min is not None and u_max is not None and np.any(u_min >= u_max):
        raise ConfigError('constraints.u_max', 'every u_max must exceed its u_min')
    box = None
    if u_min is not None or u_max is not None:
        box = Box(u_min, u_max, float(p['constraints.tolerance']))
    return Problem(model, normalization, box, p, noise_from_params(p, model.n, model.m))


def load_problem(path: str | Path, node_name: str | None = None,
                 keys: Mapping[str, Key] | None = None) -> Problem:
    """Read and validate a problem file; see :func:`problem_from_params`."""
    return problem_from_params(load_params(path, node_name), keys)
