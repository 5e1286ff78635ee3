"""The problem-file schema: every key, its type, default and meaning, and the checks.

A problem file is a ROS 2 parameters YAML (``/**:`` → ``ros__parameters:``). Nested
maps become dotted names (``system.A``), exactly as ``--params-file`` gives them to a
node, so the CLI and the nodes validate the same flat mapping with the same messages.
:data:`KEYS` holds each key of the core once, with its default; consumers (the ROS
nodes) pass their own keys on top (:func:`validate`'s ``keys``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sioc_core.errors import ConfigError
from sioc_core.limits import MAX_STEPS, read_yaml
from sioc_core.registry import METHODS

if TYPE_CHECKING:
    from collections.abc import Callable, Mapping

    from numpy.typing import NDArray

    Array = NDArray[np.float64]

__all__ = ['KEYS', 'PATH_KEYS', 'REQUIRED', 'Key', 'flatten', 'keys_table', 'load_params',
           'relative_to', 'validate']

REQUIRED = object()



@dataclass(frozen=True)
class Key:
    """One problem-file key: its type, default and documentation.

    ``kind`` is one of ``int``, ``float``, ``str``, ``bool``, ``choice`` (a string from
    ``choices``), ``floats`` (a list of numbers), ``vector`` (a number or a list of
    numbers; both become an array) or ``strs`` (a list of strings). ``default`` is
    :data:`REQUIRED` for a key that must be given, ``None`` for an optional one.
    ``low``/``high`` bound numbers, also each element of a list (``low_open`` makes the
    lower bound strict).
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



#: Every key of the core's problem file; sections not listed here (or in the keys a
#: consumer such as ``sioc_ros`` adds) are refused: a misspelt key must not be ignored.
KEYS: dict[str, Key] = {k.name: k for k in [
    Key('system.n', 'int', None, 'state dimension n (with A, B; with urdf: derived, checked)',
        low=1),
    Key('system.m', 'int', None, 'control dimension m (with A, B; with urdf: derived, checked)',
        low=1),
    Key('system.A', 'floats', None, 'row-major n*n dynamics matrix of x+ = A x + B u'),
    Key('system.B', 'floats', None, 'row-major n*m input matrix'),
    Key('system.model', 'str', None,
       "user model 'package.module:factory' instead of n, m, A, B (see README): imports "
       'and runs that Python code, so it is refused unless allowed (sioc --allow-code; '
       'node parameter node.allow_code)'),
    # --- robots from their URDF (sioc_core.robots; needs the robots extra) ---
    Key('system.urdf', 'str', None,
        'URDF file of a fixed-base robot instead of A, B or model: x = [q; v], u = tau, '
        'every joint actuated (Pinocchio); a relative path is relative to the problem '
        "file's directory; example-robot-data:NAME names a robot of example-robot-data"),
    Key('system.dt', 'float', None, 'time step (s) of the URDF model', low=0.0,
        low_open=True),
    Key('system.integrator', 'choice', None,
        'URDF model step: euler (default; semi-implicit, as Crocoddyl '
        'IntegratedActionModelEuler)', choices=('euler',)),
    Key('features.kind', 'choice', None,
        'diagonal | full: quadratic features of the linear system (default diagonal); '
        'joint_quadratic: of a URDF model (its default)',
        choices=('diagonal', 'full', 'joint_quadratic')),
    Key('features.q_ref', 'floats', None,
        'joint_quadratic: reference positions of (q - q_ref)^2, one per joint (default 0)'),
    Key('features.frame', 'str', None,
        'joint_quadratic: frame of the end-effector term 1/2 |p_frame(q) - target|^2 '
        '(the last feature)'),
    Key('features.target', 'floats', None,
        'joint_quadratic: world position x, y, z of the end-effector term'),
    Key('normalization.index', 'int', None, '0-based index of the known element of q', low=0),
    Key('normalization.value', 'float', 1.0, 'value of the known element'),
    Key('normalization.norm', 'float', None, 'known norm of q (instead of index/value)',
       low=0.0, low_open=True),
    Key('constraints.u_min', 'floats', None,
       'lower control bounds, length m (-.inf: unbounded component)', allow_inf=True),
    Key('constraints.u_max', 'floats', None,
       'upper control bounds, length m (.inf: unbounded component)', allow_inf=True),
    Key('constraints.tolerance', 'float', 1e-9,
       'a control within this distance of a bound is active', low=0.0),
    Key('estimator.method', 'choice', None,
       'rows, paper: SIOC (exact data); noisy: errors-in-variables ML for noisy data with '
       'calibrated std (needs a noise section); robust: SIOC with forgetting; molloy2020, '
       'jin2021, batch: peers. Default: noisy with a noise section, else rows',
       choices=tuple(METHODS)),
    Key('estimator.max_cycle_steps', 'int', 200,
       'a cycle longer than this restarts (bounds memory and work)', low=1, high=MAX_STEPS),
    Key('estimator.gap_min', 'float', 1e3,
       'singular-value ratio that marks the edge of the null space', low=1.0, low_open=True),
    Key('estimator.floor', 'float', None,
       'relative singular value treated as rounding noise (default 100*N*eps)',
       low=0.0, low_open=True, high=1.0),
    # --- peers and the robust SIOC ---
    Key('estimator.window', 'int', 20,
       'batch: pairs stacked; robust: effective window 1/(1-forgetting) when forgetting '
       'is not given', low=1, high=MAX_STEPS),
    Key('estimator.forgetting', 'float', None,
       'robust: forgetting factor beta in (0, 1] of the row form (default 1 - 1/window)',
       low=0.0, low_open=True, high=1.0),
    Key('estimator.robust_gap_min', 'float', 10.0,
       'robust: gap sigma_(N-1)/sigma_N that accepts an estimate', low=1.0, low_open=True),
    Key('estimator.gamma', 'float', 45.0,
       'jin2021: identified when kappa = sigma_(N-1)/sigma_N >= gamma', low=1.0,
       low_open=True),
    Key('estimator.pd_tol', 'float', None,
       'molloy2020: reduced Gram matrix is positive definite when lambda_min > '
       'pd_tol*lambda_max (default sqrt(eps) = 1.5e-8)', low=0.0, low_open=True, high=1.0),
    Key('estimator.inv_tol', 'float', 1e-10,
       'molloy2020: df/dx is refused as singular when sigma_min/sigma_max < inv_tol',
       low=0.0, low_open=True, high=1.0),
    Key('estimator.max_error', 'float', 1e-6,
       'publish a dimension-1 estimate only if its error bound is at most this (.inf: '
       'publish every one, as the paper)', low=0.0, low_open=True,
       allow_inf=True),
    # --- the certificate (sioc_core/certificate.py) ---
    Key('estimator.data_precision', 'vector', None,
       'absolute precision of the observed pairs, for the dynamics check and the '
       'certificate: one value for all, or n + m values (x, then u); default: read off '
       'the data (docs/numerics.md)', low=0.0, low_open=True),
    # --- the measurement noise of the observed pairs (the noisy-data estimator) ---
    Key('noise.state_std', 'vector', None,
        'absolute std of the measurement noise on x: one value for all, or n values',
        low=0.0, low_open=True),
    Key('noise.control_std', 'vector', None,
        'absolute std of the measurement noise on u: one value for all, or m values',
        low=0.0, low_open=True),
    Key('noise.scale', 'choice', 'given',
        'given: the stds are the noise; estimate: only their ratios are known, a common '
        'scale factor is estimated from the residuals', choices=('given', 'estimate')),
    Key('noise.loss', 'choice', 'l2',
        'l2: Gaussian noise; huber: residuals beyond 1.345 stds weigh in linearly (outliers, '
        'heavy tails)', choices=('l2', 'huber')),
    Key('demo.q_true', 'floats', None, 'true weights used by simulate and the demo publisher'),
    Key('demo.x0', 'floats', None, 'initial state, length n'),
    Key('demo.steps', 'int', 50, 'number of time steps to simulate', low=1, high=MAX_STEPS),
    Key('demo.noise_std', 'float', 0.0,
       'std of Gaussian noise added to observed x and u (a noise section gives the '
       'stds per coordinate instead)', low=0.0),
    Key('demo.seed', 'int', 0, 'random seed of the noise and of re-excitation'),
    Key('demo.q_switch', 'floats', None,
        'weights from demo.switch_step on (one per feature): simulate and demo_lqr switch '
        'the gain to them mid-run, from the state reached'),
    Key('demo.switch_step', 'int', None,
        'the pair (0-based, over the whole run) from which demo.q_switch holds', low=1),
    Key('demo.rate', 'float', 50.0,
       'demo publisher: pairs per second (robot_planner: 1/system.dt unless given)',
       low=0.0, low_open=True),
    Key('demo.episode_steps', 'int', 100,
       'demo publisher: re-excite with a new random x0 after this many steps (0: never; '
       'robot_planner: pairs per episode, 0: demo.steps)',
       low=0, high=MAX_STEPS),
    Key('demo.min_norm', 'float', 1e-3,
       'demo publisher: re-excite when ||x|| falls below this', low=0.0),
    Key('demo.max_steps', 'int', 0,
       'demo publisher: exit (code 0) after publishing this many pairs (0: run forever)',
       low=0),
    Key('demo.wait_for_subscribers', 'int', 0,
       'demo publisher: wait until state and control (robot_planner: joint_states) each '
       'have this many subscribers',
       low=0),
    Key('demo.extra_joints', 'strs', None,
        'robot_planner: unrelated joints also published on joint_states (random values), '
        'which the estimator must ignore'),
]}

#: Keys owned by others, not checked here unless ``keys`` claims them: rclpy's own
#: parameters, a user model's factory arguments, and the ROS layer's sections (the node
#: input, diagnostics and executor keys: ``sioc_ros.pipeline.params``).
FOREIGN_PREFIXES: tuple[str, ...] = ('use_sim_time', 'qos_overrides.', 'system.params.',
                                     'input.', 'diagnostics.', 'node.')


#: Keys holding a file path: a relative one is relative to the problem file's directory.
PATH_KEYS = ('system.urdf',)

#: Values of :data:`PATH_KEYS` that name a resource rather than a path (kept as given).
RESOURCE_PREFIXES = ('example-robot-data:',)


# --------------------------------------------------------------------------- reading
def relative_to(flat: dict[str, Any], directory: str | Path) -> dict[str, Any]:
    """``flat`` with each relative path of :data:`PATH_KEYS` joined to ``directory``.

    Absolute paths, resource names (:data:`RESOURCE_PREFIXES`) and non-strings (left
    for :func:`validate` to refuse) are kept as given.
    """
    out = dict(flat)
    for key in PATH_KEYS:
        value = out.get(key)
        if (isinstance(value, str) and value and not value.startswith(RESOURCE_PREFIXES)
                and not Path(value).is_absolute()):
            out[key] = str(Path(directory).absolute() / value)
    return out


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


def load_params(path: str | Path, node_name: str | None = None, *,
                resolve: bool = True) -> dict[str, Any]:
    """Read a ROS 2 parameters file into one flat mapping.

    The ``/**`` section is read first, then the section of ``node_name`` (with or
    without a leading ``/``) on top, as ``--params-file`` does for that node. With
    ``resolve`` (default), relative paths (``system.urdf``) become relative to the
    file's directory (:func:`relative_to`), so the file works from any directory.

    Raises
    ------
    ConfigError
        Unreadable file, malformed YAML, beyond a limit of :func:`read_yaml`, or no
        ``ros__parameters`` section; the key named is the file path.
    """
    where = str(path)
    doc = read_yaml(path)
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
    return relative_to(flat, Path(path).parent) if resolve else flat


# --------------------------------------------------------------------------- checking
def _number(key: str, value: Any, allow_inf: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(key, f'expected a number, got {value!r}')
    out = float(value)
    if math.isnan(out) or (math.isinf(out) and not allow_inf):
        raise ConfigError(key, f'must be finite, got {value!r}')
    return out


def _integer(spec: Key, value: Any) -> int:
    # 4.0 is refused as a float for an int key (as rclpy refuses a double for an
    # integer parameter): a typed file must not change meaning by a decimal point
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ConfigError(spec.name, f'expected an integer, got {value!r}')
    _in_range(spec, int(value), value)
    return int(value)


def _float(spec: Key, value: Any) -> float:
    return _in_range(spec, _number(spec.name, value, spec.allow_inf), value)


def _in_range(spec: Key, out: float, value: Any) -> float:
    if spec.low is not None and (out < spec.low or (spec.low_open and out == spec.low)):
        rel = '>' if spec.low_open else '>='
        raise ConfigError(spec.name, f'must be {rel} {spec.low:g}, got {value!r}')
    if spec.high is not None and out > spec.high:
        raise ConfigError(spec.name, f'must be <= {spec.high:g}, got {value!r}')
    return out


def _bool(spec: Key, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(spec.name, f'expected true or false, got {value!r}')
    return value


def _string(spec: Key, value: Any) -> str:
    if not isinstance(value, str) or not value:
        raise ConfigError(spec.name, f'expected a non-empty string, got {value!r}')
    if spec.choices and value not in spec.choices:
        raise ConfigError(spec.name, f"unknown value {value!r}; expected one of "
                                     f"{', '.join(spec.choices)}")
    return value


def _list(spec: Key, value: Any, what: str) -> list[Any]:
    if isinstance(value, (str, bytes, dict)) or not hasattr(value, '__len__'):
        raise ConfigError(spec.name, f'expected a list of {what}, got {value!r}')
    if len(value) == 0:
        raise ConfigError(spec.name, 'must not be empty')
    return list(value)


def _floats(spec: Key, value: Any) -> Array:
    items = _list(spec, value, 'numbers')
    out = [_in_range(spec, _number(f'{spec.name}[{i}]', v, spec.allow_inf), v)
           for i, v in enumerate(items)]
    return np.array(out, dtype=float)


def _vector(spec: Key, value: Any) -> Array:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return np.array([_float(spec, value)])
    return _floats(spec, value)


def _strings(spec: Key, value: Any) -> list[str]:
    items = _list(spec, value, 'strings')
    for i, v in enumerate(items):
        if not isinstance(v, str) or not v:
            raise ConfigError(f'{spec.name}[{i}]', f'expected a non-empty string, got {v!r}')
    return [str(v) for v in items]


#: How each :attr:`Key.kind` is checked and converted.
_CONVERT: dict[str, Callable[[Key, Any], Any]] = {
    'int': _integer, 'float': _float, 'bool': _bool, 'str': _string, 'choice': _string,
    'floats': _floats, 'vector': _vector, 'strs': _strings}


def validate(flat: Mapping[str, Any], keys: Mapping[str, Key] | None = None) -> dict[str, Any]:
    """Check types and ranges of every known key, fill defaults, refuse unknown keys.

    Returns a new mapping holding every key of ``keys`` (``None`` where optional and
    absent), converted (``floats`` become ``ndarray``), plus the foreign keys as given.
    """
    keys = KEYS if keys is None else keys
    owned = {name.split('.', 1)[0] + '.' for name in keys}
    foreign = tuple(p for p in FOREIGN_PREFIXES if p not in owned)
    out: dict[str, Any] = {}
    for name, value in flat.items():
        spec = keys.get(name)
        if spec is None and name.startswith(foreign):
            out[name] = value
            continue
        if spec is None:
            section = name.split('.', 1)[0]
            known = sorted(k for k in keys if k.startswith(f'{section}.'))
            hint = f"; known keys: {', '.join(known)}" if known else ''
            raise ConfigError(name, f'unknown key{hint}')
        out[name] = None if value is None else _CONVERT[spec.kind](spec, value)
    for name, spec in keys.items():
        if out.get(name) is None:
            if spec.default is REQUIRED:
                raise ConfigError(name, 'missing (required)')
            out[name] = spec.default
    return out


def keys_table(keys: Mapping[str, Key] | None = None) -> str:
    """The docs' table of every problem-file key (markdown), made from ``keys``."""
    lines = ['| key | type | default | meaning |', '|---|---|---|---|']
    for key in (KEYS if keys is None else keys).values():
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
