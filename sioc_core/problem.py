"""The problem file: one ROS 2 parameters file for the CLI and the nodes.

A problem file is a ROS 2 parameters YAML (``/**:`` → ``ros__parameters:``). Nested
maps become dotted names (``system.A``), exactly as ``--params-file`` gives them to
a node, so the CLI and the nodes validate the same flat mapping with the same
messages. Every key is listed in :data:`KEYS` (the README's table is made from it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from sioc_core.certificate import CertificateRule
from sioc_core.errors import ConfigError, ModelError
from sioc_core.estimator import SIOC, Box, Normalization
from sioc_core.models import LinearModel, Model, load_model

if TYPE_CHECKING:
    from collections.abc import Callable, Mapping

    from numpy.typing import NDArray

    Array = NDArray[np.float64]

__all__ = [
    'KEYS',
    'Demo',
    'Key',
    'Problem',
    'flatten',
    'load_params',
    'load_problem',
    'problem_from_params',
    'validate',
]

REQUIRED = object()


@dataclass(frozen=True)
class Key:
    """One problem-file key: its type, default and documentation.

    ``kind`` is one of ``int``, ``float``, ``str``, ``bool``, ``floats`` (a list of
    numbers) or ``choice`` (a string from ``choices``). ``default`` is
    :data:`REQUIRED` for a key that must be given, ``None`` for an optional one.
    ``low``/``high`` bound numbers (``low_open`` makes the lower bound strict).
    """

    name: str
    kind: str
    default: Any
    doc: str
    choices: tuple[str, ...] = ()
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    allow_inf: bool = False


def _k(name: str, kind: str, default: Any, doc: str, **kw: Any) -> Key:
    return Key(name, kind, default, doc, **kw)


#: Every key a problem file may hold; sections not listed here belong to nobody and are
#: refused (a misspelt key must not be silently ignored).
KEYS: dict[str, Key] = {k.name: k for k in [
    _k('system.n', 'int', None, 'state dimension n (with A, B; with urdf: derived, checked)',
       low=1),
    _k('system.m', 'int', None, 'control dimension m (with A, B; with urdf: derived, checked)',
       low=1),
    _k('system.A', 'floats', None, 'row-major n*n dynamics matrix of x+ = A x + B u'),
    _k('system.B', 'floats', None, 'row-major n*m input matrix'),
    _k('system.model', 'str', None,
       "user model 'package.module:factory' instead of n, m, A, B (see README)"),
    # --- robots from their URDF (sioc_core.robots; needs the robots extra) ---
    _k('system.urdf', 'str', None,
       'URDF file of a fixed-base robot instead of A, B or model: x = [q; v], u = tau, '
       'every joint actuated (Pinocchio)'),
    _k('system.dt', 'float', None, 'time step (s) of the URDF model', low=0.0, low_open=True),
    _k('system.integrator', 'choice', None,
       'URDF model step: euler (default; semi-implicit, as Crocoddyl '
       'IntegratedActionModelEuler)', choices=('euler',)),
    _k('features.kind', 'choice', None,
       'diagonal | full: quadratic features of the linear system (default diagonal); '
       'joint_quadratic: of a URDF model (its default)',
       choices=('diagonal', 'full', 'joint_quadratic')),
    _k('features.q_ref', 'floats', None,
       'joint_quadratic: reference positions of (q - q_ref)^2, one per joint (default 0)'),
    _k('features.frame', 'str', None,
       'joint_quadratic: frame of the end-effector term 1/2 |p_frame(q) - target|^2 '
       '(the last feature)'),
    _k('features.target', 'floats', None,
       'joint_quadratic: world position x, y, z of the end-effector term'),
    _k('normalization.index', 'int', None, '0-based index of the known element of q', low=0),
    _k('normalization.value', 'float', 1.0, 'value of the known element'),
    _k('normalization.norm', 'float', None, 'known norm of q (instead of index/value)',
       low=0.0, low_open=True),
    _k('constraints.u_min', 'floats', None,
       'lower control bounds, length m (-.inf: unbounded component)', allow_inf=True),
    _k('constraints.u_max', 'floats', None,
       'upper control bounds, length m (.inf: unbounded component)', allow_inf=True),
    _k('constraints.tolerance', 'float', 1e-9,
       'a control within this distance of a bound is active', low=0.0),
    _k('estimator.method', 'choice', 'rows',
       'rows, paper: SIOC; robust: SIOC for noisy data; molloy2020, jin2021, batch: peers',
       choices=('rows', 'paper', 'robust', 'molloy2020', 'jin2021', 'batch')),
    _k('estimator.max_cycle_steps', 'int', 200,
       'a cycle longer than this restarts (bounds memory and work)', low=1),
    _k('estimator.gap_min', 'float', 1e3,
       'singular-value ratio that marks the edge of the null space', low=1.0, low_open=True),
    _k('estimator.floor', 'float', None,
       'relative singular value treated as rounding noise (default 100*N*eps)',
       low=0.0, low_open=True, high=1.0),
    # --- peers and noise-robust SIOC (issue 5): methods robust, molloy2020, jin2021, batch ---
    _k('estimator.window', 'int', 20,
       'batch: pairs stacked; robust: effective window 1/(1-forgetting) when forgetting '
       'is not given', low=1),
    _k('estimator.forgetting', 'float', None,
       'robust: forgetting factor beta in (0, 1] of the row form (default 1 - 1/window)',
       low=0.0, low_open=True, high=1.0),
    _k('estimator.robust_gap_min', 'float', 10.0,
       'robust: gap sigma_(N-1)/sigma_N that accepts an estimate', low=1.0, low_open=True),
    _k('estimator.gamma', 'float', 45.0,
       'jin2021: identified when kappa = sigma_(N-1)/sigma_N >= gamma', low=1.0,
       low_open=True),
    _k('estimator.pd_tol', 'float', None,
       'molloy2020: reduced Gram matrix is positive definite when lambda_min > '
       'pd_tol*lambda_max (default sqrt(eps) = 1.5e-8)', low=0.0, low_open=True, high=1.0),
    _k('estimator.inv_tol', 'float', 1e-10,
       'molloy2020: df/dx is refused as singular when sigma_min/sigma_max < inv_tol',
       low=0.0, low_open=True, high=1.0),
    _k('estimator.max_error', 'float', 1e-6,
       'publish a dimension-1 estimate only if its error bound is at most this (.inf: '
       'publish every one, as the paper)', low=0.0, low_open=True,
       allow_inf=True),
    # --- numerical trust (issue 6): the certificate (sioc_core/certificate.py) ---
    _k('estimator.data_precision', 'float', None,
       'rows: relative precision of the observed pairs, for the certificate (default: '
       'machine eps, i.e. noiseless data)', low=0.0, low_open=True, high=1.0),
    _k('demo.q_true', 'floats', None, 'true weights used by simulate and the demo publisher'),
    _k('demo.x0', 'floats', None, 'initial state, length n'),
    _k('demo.steps', 'int', 50, 'number of time steps to simulate', low=1),
    _k('demo.noise_std', 'float', 0.0, 'std of Gaussian noise added to observed x and u',
       low=0.0),
    _k('demo.seed', 'int', 0, 'random seed of the noise and of re-excitation'),
    # --- ROS 2 nodes (issue 3): estimator node input/diagnostics, demo LQR publisher ---
    _k('input.mode', 'choice', 'stamped',
       'stamped: JointState paired by header.stamp | array: Float64MultiArray in arrival '
       'order', choices=('stamped', 'array')),
    _k('input.velocity', 'bool', False,
       'state = JointState position then velocity (n/2 each) instead of position only'),
    _k('input.slop', 'float', 0.0,
       'largest state/control stamp difference (s) still paired; 0: exact match', low=0.0),
    _k('input.buffer', 'int', 10,
       'unpaired messages kept per stream; older ones are dropped and counted', low=1),
    _k('input.max_age', 'float', 1.0,
       'an unpaired message this much (s) older than the newest stamp is dropped, counted',
       low=0.0, low_open=True),
    _k('input.period', 'float', None,
       'sampling period (s) for missing-step detection; default: learned from the stream',
       low=0.0, low_open=True),
    _k('input.gap_factor', 'float', 1.5,
       'a stamp gap above gap_factor periods is a missing step (new cycle)',
       low=1.0, low_open=True),
    _k('input.qos_depth', 'int', 100,
       'depth of the reliable state/control subscriptions (KEEP_LAST)', low=1),
    _k('node.executor', 'choice', 'events',
       'estimator node executor: events (rclpy.experimental.EventsExecutor, less overhead '
       'per message; stamped mode) | single (SingleThreadedExecutor; array mode always)',
       choices=('events', 'single')),
    _k('diagnostics.period', 'float', 1.0, 'seconds between /diagnostics messages',
       low=0.0, low_open=True),
    _k('diagnostics.warn_after', 'float', 10.0,
       'WARN when no identification for this long (s, steady clock)', low=0.0,
       low_open=True),
    _k('demo.rate', 'float', 50.0, 'demo publisher: pairs per second', low=0.0,
       low_open=True),
    _k('demo.episode_steps', 'int', 100,
       'demo publisher: re-excite with a new random x0 after this many steps (0: never)',
       low=0),
    _k('demo.min_norm', 'float', 1e-3,
       'demo publisher: re-excite when ||x|| falls below this', low=0.0),
    _k('demo.max_steps', 'int', 0,
       'demo publisher: exit (code 0) after publishing this many pairs (0: run forever)',
       low=0),
    _k('demo.wait_for_subscribers', 'int', 0,
       'demo publisher: wait until state and control each have this many subscribers',
       low=0),
]}

#: Sections owned by other consumers (ROS nodes, rclpy itself); not checked here.
FOREIGN_PREFIXES: tuple[str, ...] = ('use_sim_time', 'qos_overrides.', 'system.params.')


def register(*keys: Key) -> None:
    """Add keys (e.g. a node's ``input.*``) to :data:`KEYS`, the one list of keys."""
    for key in keys:
        KEYS[key.name] = key


# --------------------------------------------------------------------------- reading
def flatten(tree: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """Nested mappings to dotted names, as ROS 2 does for ``ros__parameters``."""
    flat: dict[str, Any] = {}
    for name, value in tree.items():
        dotted = f'{prefix}{name}'
        if isinstance(value, dict):
            flat.update(flatten(value, f'{dotted}.'))
        else:
            flat[dotted] = value
    return flat


def load_params(path: str | Path, node_name: str | None = None) -> dict[str, Any]:
    """Read a ROS 2 parameters file into one flat mapping.

    The ``/**`` section is read first, then the section of ``node_name`` (with or
    without a leading ``/``) on top, as ``--params-file`` does for that node.

    Raises
    ------
    ConfigError
        Unreadable file, malformed YAML, or no ``ros__parameters`` section; the key
        named is the file path.
    """
    where = str(path)
    try:
        text = Path(path).read_text(encoding='utf-8')
    except OSError as exc:
        raise ConfigError(where, f'cannot read the file ({exc.strerror or exc})') from None
    except UnicodeDecodeError as exc:  # issue 6: a binary or non-UTF-8 file
        raise ConfigError(where, f'not a UTF-8 text file (byte {exc.start})') from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        at = f' at line {mark.line + 1}' if mark is not None else ''
        raise ConfigError(where, f'malformed YAML{at}: {getattr(exc, "problem", exc)}') from None
    if not isinstance(doc, dict):
        raise ConfigError(where, "expected a mapping like '/**: {ros__parameters: {...}}'")
    names = ['/**', '**']
    if node_name:
        names += [node_name, f'/{node_name}']
    flat: dict[str, Any] = {}
    found = False
    for name in names:
        section = doc.get(name)
        if section is None:
            continue
        if not isinstance(section, dict) or not isinstance(section.get('ros__parameters'), dict):
            raise ConfigError(where, f"section '{name}' has no 'ros__parameters' mapping")
        flat.update(flatten(section['ros__parameters']))
        found = True
    if not found:
        raise ConfigError(where, "no '/**' section with 'ros__parameters' (ROS 2 params file)")
    return flat


# --------------------------------------------------------------------------- checking
def _number(key: str, value: Any, allow_inf: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(key, f'expected a number, got {value!r}')
    out = float(value)
    if math.isnan(out) or (math.isinf(out) and not allow_inf):
        raise ConfigError(key, f'must be finite, got {value!r}')
    return out


def _convert(spec: Key, value: Any) -> Any:
    key = spec.name
    if spec.kind == 'int':
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                raise ConfigError(key, f'expected an integer, got {value!r}')
        out: Any = int(value)
    elif spec.kind == 'float':
        out = _number(key, value, spec.allow_inf)
    elif spec.kind == 'bool':
        if not isinstance(value, bool):
            raise ConfigError(key, f'expected true or false, got {value!r}')
        out = value
    elif spec.kind in ('str', 'choice'):
        if not isinstance(value, str) or not value:
            raise ConfigError(key, f'expected a non-empty string, got {value!r}')
        if spec.choices and value not in spec.choices:
            raise ConfigError(key, f"unknown value {value!r}; expected one of "
                                   f"{', '.join(spec.choices)}")
        out = value
    elif spec.kind == 'floats':
        if isinstance(value, (str, bytes, dict)) or not hasattr(value, '__len__'):
            raise ConfigError(key, f'expected a list of numbers, got {value!r}')
        out = np.array([_number(f'{key}[{i}]', v, spec.allow_inf) for i, v in enumerate(value)],
                       dtype=float)
        if out.size == 0:
            raise ConfigError(key, 'must not be empty')
        return out
    else:  # pragma: no cover - a programming error in KEYS
        raise ConfigError(key, f'unknown key kind {spec.kind!r}')
    if spec.kind in ('int', 'float'):
        if spec.low is not None and (out < spec.low or (spec.low_open and out == spec.low)):
            rel = '>' if spec.low_open else '>='
            raise ConfigError(key, f'must be {rel} {spec.low:g}, got {value!r}')
        if spec.high is not None and out > spec.high:
            raise ConfigError(key, f'must be <= {spec.high:g}, got {value!r}')
    return out


def validate(flat: Mapping[str, Any], keys: Mapping[str, Key] | None = None) -> dict[str, Any]:
    """Check types and ranges of every known key, fill defaults, refuse unknown keys.

    Returns a new mapping holding every key of ``keys`` (``None`` where optional and
    absent), converted (``floats`` become ``ndarray``), plus the foreign keys as given.
    """
    keys = KEYS if keys is None else keys
    out: dict[str, Any] = {}
    for name, value in flat.items():
        if name.startswith(FOREIGN_PREFIXES):
            out[name] = value
            continue
        spec = keys.get(name)
        if spec is None:
            section = name.split('.', 1)[0]
            known = sorted(k for k in keys if k.startswith(f'{section}.'))
            hint = f"; known keys: {', '.join(known)}" if known else ''
            raise ConfigError(name, f'unknown key{hint}')
        out[name] = None if value is None else _convert(spec, value)
    for name, spec in keys.items():
        if out.get(name) is None:
            if spec.default is REQUIRED:
                raise ConfigError(name, 'missing (required)')
            out[name] = spec.default
    return out


def _length(params: Mapping[str, Any], key: str, size: int, what: str) -> Array | None:
    value = params.get(key)
    if value is None:
        return None
    if value.shape[0] != size:
        raise ConfigError(key, f'expected {size} values ({what}), got {value.shape[0]}')
    return value


# --------------------------------------------------------------------------- the problem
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

    def estimator(self, method: str | None = None) -> SIOC:
        """A fresh estimator for this problem (``method`` overrides the file)."""
        return make_estimator(self, method)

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


#: Estimator factories by ``estimator.method``; baselines register theirs here.
ESTIMATORS: dict[str, Callable[[Problem], Any]] = {}


# --- peers and noise-robust SIOC (issue 5); imported on use (no import cycle) ---
def _robust(problem: Problem) -> Any:
    from sioc_core import robust  # noqa: PLC0415

    return robust.from_problem(problem)


def _peer(name: str) -> Callable[[Problem], Any]:
    def factory(problem: Problem) -> Any:
        from sioc_core import baselines  # noqa: PLC0415

        return baselines.from_problem(name, problem)

    return factory


ESTIMATORS.update({'robust': _robust, 'molloy2020': _peer('molloy2020'),
                   'jin2021': _peer('jin2021'), 'batch': _peer('batch')})


def make_estimator(problem: Problem, method: str | None = None) -> Any:
    """Build the estimator named by ``method`` (default ``estimator.method``)."""
    name = method or problem.method
    p = problem.params
    if name in ('rows', 'paper'):
        est = SIOC(problem.model, problem.normalization, problem.box, method=name,  # type: ignore[arg-type]
                   max_cycle_steps=int(p['estimator.max_cycle_steps']),
                   gap_min=float(p['estimator.gap_min']), floor=p['estimator.floor'],
                   max_error=float(p['estimator.max_error']))
        if p.get('estimator.data_precision') is not None:  # issue 6: noisy data
            est.certificate_rule = CertificateRule(
                data_precision=float(p['estimator.data_precision']))
        return est
    factory = ESTIMATORS.get(name)
    if factory is None:
        known = ', '.join(['rows', 'paper', *ESTIMATORS])
        raise ConfigError('estimator.method', f'unknown method {name!r}; expected one of {known}')
    return factory(problem)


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


def problem_from_params(flat: Mapping[str, Any]) -> Problem:
    """Validate a flat parameter mapping (file or ROS node) into a :class:`Problem`.

    Raises
    ------
    ConfigError
        Naming the first bad key: wrong type or length, non-finite, out of range,
        unknown, or missing.
    """
    p = validate(flat)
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


def load_problem(path: str | Path, node_name: str | None = None) -> Problem:
    """Read and validate a problem file; see :func:`problem_from_params`."""
    return problem_from_params(load_params(path, node_name))


def keys_table() -> str:
    """The README's table of every problem-file key (markdown), made from :data:`KEYS`."""
    lines = ['| key | type | default | meaning |', '|---|---|---|---|']
    for key in KEYS.values():
        if key.default is REQUIRED:
            default = 'required'
        elif key.default is None:
            default = '—'
        else:
            default = f'`{key.default}`'
        kind = ' / '.join(key.choices) if key.choices else key.kind
        doc = key.doc.replace('|', '\\|')  # a bare '|' would split the cell
        lines.append(f'| `{key.name}` | {kind} | {default} | {doc} |')
    return '\n'.join(lines) + '\n'
