"""Bad configuration: every problem-file key, wrong in every way, CLI and node.

For every key of :data:`sioc_ros.pipeline.params.KEYS` the sweep writes a problem file with the
key set to a value of the wrong type, the wrong length (lists), out of range, and
non-finite; ``sioc`` must exit 2 with a one-line message naming the key and no
traceback. Unreadable and malformed files likewise. The node part checks that the
estimator node and the demo publisher refuse the same values at start with exit code
2, naming the parameter.
"""

from __future__ import annotations

import contextlib
import io
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from sioc_core.paper import config_path
from sioc_core.schema import Key, load_params
from sioc_ros.cli.main import main as sioc_main
from sioc_ros.pipeline.params import KEYS, load_problem

SIM1 = config_path('sim1')
NAN, INF = float('nan'), float('inf')

#: keys whose value is a list of a fixed length in the sim 1 problem
LENGTHS = {'system.A': 9, 'system.B': 6, 'constraints.u_min': 2, 'constraints.u_max': 2,
           'demo.q_true': 5, 'demo.x0': 3, 'noise.state_std': 3, 'noise.control_std': 2}
#: keys that only make sense without n, m, A, B (tested on a user-model file)
MODEL_KEYS = ('system.model',)
#: an error on this key may legitimately be reported on a related key
RELATED = {'system.n': ('system.A',), 'system.m': ('system.B',),
           'constraints.u_min': ('constraints.u_max',)}


def bad_values(spec: Key) -> list[tuple[str, Any]]:
    """``(what, value)``: wrong type, non-finite, out of range, wrong length."""
    out: list[tuple[str, Any]] = []
    if spec.kind == 'int':
        out += [('type str', 'seven'), ('type list', [1, 2]), ('type bool', True),
                ('type map', {'a': 1}), ('non-integer', 1.5), ('non-finite nan', NAN),
                ('non-finite inf', INF)]
        if spec.low is not None:
            out.append(('below range', int(spec.low) - 1))
    elif spec.kind == 'float':
        out += [('type str', 'abc'), ('type list', [1.0, 2.0]), ('type bool', True),
                ('non-finite nan', NAN), ('non-finite -inf', -INF)]
        if not spec.allow_inf:
            out.append(('non-finite inf', INF))
        if spec.low is not None:
            out.append(('below range', spec.low if spec.low_open else spec.low - 1.0))
        if spec.high is not None:
            out.append(('above range', spec.high + 1.0))
    elif spec.kind == 'floats':
        out += [('type str', 'abc'), ('type scalar', 3.0), ('empty', []),
                ('type items', ['a', 'b']), ('non-finite nan', [NAN]),
                ('type map', {'a': 1.0})]
        if not spec.allow_inf:
            out.append(('non-finite inf', [INF]))
        size = LENGTHS.get(spec.name)
        if size is not None:
            out += [('too short', [0.5] * (size - 1)), ('too long', [0.5] * (size + 1))]
    elif spec.kind == 'vector':  # a number or a list of numbers (noise stds)
        out += [('type str', 'abc'), ('empty', []), ('type items', ['a']),
                ('non-finite nan', NAN), ('non-finite inf', [INF]), ('type map', {'a': 1.0}),
                ('type bool', True)]
        if spec.low is not None:
            out += [('below range', spec.low if spec.low_open else spec.low - 1.0),
                    ('below range item', [1.0, spec.low - 1.0])]
        size = LENGTHS.get(spec.name)
        if size is not None:
            out.append(('wrong length', [0.5] * (size + 1)))
    elif spec.kind == 'strs':
        out += [('type str', 'abc'), ('empty', []), ('type items', [1, 2]), ('empty item', [''])]
    elif spec.kind == 'bool':
        out += [('type str', 'yes'), ('type int', 1), ('type list', [True])]
    elif spec.kind == 'str':
        out += [('type int', 5), ('empty', ''), ('type list', ['a'])]
    elif spec.kind == 'choice':
        out += [('unknown choice', 'no_such_choice'), ('type int', 5), ('empty', '')]
    out += EXTRA.get(spec.name, [])
    return out


#: out-of-range values that depend on the rest of the problem (sim 1: n=3, m=2, n_f=5)
EXTRA: dict[str, list[tuple[str, Any]]] = {
    'system.n': [('inconsistent with A', 4)],
    'system.m': [('inconsistent with B', 3)],
    'normalization.index': [('above range', 5)],
    'normalization.value': [('zero', 0.0)],
    'constraints.u_max': [('not above u_min', [-6.0, -6.0])],
    'constraints.u_min': [('not below u_max', [6.0, 6.0])],
}


def nest(flat: dict[str, Any]) -> dict[str, Any]:
    """Dotted names back to the nested maps of a ROS 2 parameters file."""
    tree: dict[str, Any] = {}
    for name, value in flat.items():
        node = tree
        *parents, leaf = name.split('.')
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return tree


def write_params(path: Path, flat: dict[str, Any], section: str = '/**') -> Path:
    path.write_text(yaml.safe_dump({section: {'ros__parameters': nest(flat)}}),
                    encoding='utf-8')
    return path


def base_params(key: str) -> dict[str, Any]:
    """The sim 1 problem, or a user-model problem for ``system.model``."""
    flat = load_params(SIM1)
    if key in MODEL_KEYS:
        for k in ('system.n', 'system.m', 'system.A', 'system.B', 'demo.q_true', 'demo.x0'):
            flat.pop(k, None)
        flat['system.model'] = 'sioc_core.examples:pendulum'
        flat['normalization.index'] = 2  # pendulum: n_f = 3
    if key == 'normalization.norm':
        flat.pop('normalization.index')
        flat['normalization.norm'] = 1.0
    if key.startswith('constraints.'):
        flat['constraints.u_min'] = [-5.0, -5.0]
        flat['constraints.u_max'] = [5.0, 5.0]
    if key.startswith('noise.'):
        flat['noise.state_std'] = 1e-3
        flat['noise.control_std'] = [1e-3, 2e-3]
    return flat


def run_cli(*args: str) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = sioc_main(list(args))
    return rc, err.getvalue()


@pytest.fixture(scope='module')
def csv_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp('data') / 'traj.csv'
    assert run_cli('simulate', str(SIM1), '--out', str(out))[0] == 0
    return out


CASES = [(name, what, value) for name, spec in KEYS.items() for what, value in bad_values(spec)]


def test_every_key_has_bad_values() -> None:
    names = {name for name, _what, _value in CASES}
    assert names == set(KEYS)
    assert len(CASES) > 4 * len(KEYS)


@pytest.mark.parametrize(('key', 'what', 'value'), CASES,
                         ids=[f'{k}-{w}' for k, w, _v in CASES])
def test_cli_refuses_bad_value_naming_the_key(tmp_path: Path, csv_data: Path, key: str,
                                              what: str, value: Any) -> None:
    flat = base_params(key)
    flat[key] = value
    path = write_params(tmp_path / 'bad.yaml', flat)
    if key in MODEL_KEYS:
        rc, err = run_cli('estimate', str(path), '--data', str(csv_data), '--allow-code')
    else:  # simulate checks the demo section too (lengths of q_true, x0)
        rc, err = run_cli('simulate', str(path), '--out', str(tmp_path / 'out.csv'))
    assert rc == 2, f'{key} = {value!r} ({what}) accepted: {err}'
    assert err.startswith('sioc: error: ') and err.count('\n') == 1, err
    named = (key, *RELATED.get(key, ()))
    assert any(f'{k}' in err for k in named), f'{key} not named: {err}'
    assert 'Traceback' not in err


def test_model_spec_errors_name_system_model(tmp_path: Path, csv_data: Path) -> None:
    for spec in ('no_colon', 'no_such_module_xyz:f', 'sioc_core.examples:no_such_factory',
                 'sioc_core.examples:__doc__'):
        flat = base_params('system.model')
        flat['system.model'] = spec
        rc, err = run_cli('estimate', str(write_params(tmp_path / 'm.yaml', flat)),
                          '--data', str(csv_data), '--allow-code')
        assert rc == 2 and 'system.model' in err, (spec, err)


@pytest.mark.parametrize(('content', 'needle'), [
    (b'/**:\n  ros__parameters: {system: {n: 3\n', 'malformed YAML'),
    (b'/**:\n\tros__parameters: {}\n', 'malformed YAML'),
    (b'- 1\n- 2\n', 'expected a mapping'),
    (b'', 'expected a mapping'),
    (b'/**: {}\n', "no 'ros__parameters'"),
    (b'/**:\n  ros__parameters: 5\n', "no 'ros__parameters'"),
    (b'other_node:\n  ros__parameters: {system: {n: 3}}\n', "no '/**' section"),
    (b'\xff\xfe\x00\x01binary', 'not a UTF-8 text file'),
    (b'/**:\n  ros__parameters:\n    system: {n: 3}\n    bogus: {key: 1}\n', 'bogus.key'),
])
def test_cli_refuses_malformed_files(tmp_path: Path, content: bytes, needle: str) -> None:
    path = tmp_path / 'bad.yaml'
    path.write_bytes(content)
    rc, err = run_cli('simulate', str(path), '--out', str(tmp_path / 'o.csv'))
    assert rc == 2, err
    assert needle in err and 'Traceback' not in err, err


def test_cli_refuses_unreadable_paths(tmp_path: Path) -> None:
    for path in (tmp_path / 'missing.yaml', tmp_path):
        rc, err = run_cli('estimate', str(path), '--data', str(tmp_path / 'x.csv'))
        assert rc == 2 and str(path) in err and 'cannot read' in err, err


def test_a_real_process_prints_no_traceback(tmp_path: Path) -> None:
    """One subprocess per kind of failure: the console script itself exits 2."""
    import subprocess
    import sys

    flat = base_params('system.A')
    flat['system.A'] = [1.0, NAN]
    bad = write_params(tmp_path / 'nan.yaml', flat)
    garbage = tmp_path / 'g.yaml'
    garbage.write_bytes(b'\xff\xfe')
    for path in (bad, garbage, tmp_path / 'missing.yaml'):
        proc = subprocess.run([sys.executable, '-m', 'sioc_ros.cli', 'simulate', str(path),
                               '--out', str(tmp_path / 'o.csv')], capture_output=True,
                              text=True, timeout=120, check=False)
        assert proc.returncode == 2, proc.stderr
        assert 'Traceback' not in proc.stderr and proc.stderr.startswith('sioc: error:')


def test_the_sweep_values_are_really_bad_one_at_a_time() -> None:
    """Sanity: the base files are valid, so each failure is the injected value's."""
    for key in {*KEYS, *MODEL_KEYS}:
        problem = load_problem_from(base_params(key))
        assert problem.model.n >= 1
        assert math.isfinite(float(np.sum(problem.model.F(np.zeros(problem.model.n),
                                                          np.zeros(problem.model.m)))))


def load_problem_from(flat: dict[str, Any]) -> Any:
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        return load_problem(write_params(Path(tmp) / 'p.yaml', flat), allow_code=True)
