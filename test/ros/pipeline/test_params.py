"""Problem files: the keys of the issue, defaults, and a clear error for each bad value."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from sioc_core import ConfigError
from sioc_core.paper import config_path
from sioc_core.schema import load_params
from sioc_ros.pipeline.params import KEYS, load_problem, problem_from_params

BASE = {
    'system.n': 3, 'system.m': 2,
    'system.A': [0.9654, 5.4572, 0.0, -0.0013, 0.9545, 0.0, -0.0038, 5.5437, 1.0],
    'system.B': [0.0284, 0.0142, 0.020, 0.010, 0.056, 0.028],
    'features.kind': 'diagonal',
    'normalization.index': 4, 'normalization.value': 1.0,
}


def write(tmp_path: Path, params: dict, node: str = '/**') -> Path:
    tree: dict = {}
    for key, value in params.items():
        *parents, leaf = key.split('.')
        cursor = tree
        for p in parents:
            cursor = cursor.setdefault(p, {})
        cursor[leaf] = value
    path = tmp_path / 'problem.yaml'
    path.write_text(yaml.safe_dump({node: {'ros__parameters': tree}}))
    return path


def test_shipped_configs_load() -> None:
    sim1 = load_problem(config_path('sim1'))
    assert (sim1.model.n, sim1.model.m, sim1.model.n_f) == (3, 2, 5)
    assert sim1.box is None and sim1.method == 'rows'
    assert sim1.params['estimator.max_cycle_steps'] == 200
    sim2 = load_problem(config_path('sim2'))
    assert sim2.box is not None and sim2.box.u_max is None
    np.testing.assert_array_equal(sim2.box.u_min, [-0.2, -0.2])
    demo = sim2.demo()
    np.testing.assert_array_equal(demo.q_true, [1, 4, 2, 3, 1])


def test_issue_example_keys(tmp_path: Path) -> None:
    params = {**BASE, 'constraints.u_min': [-0.2, -0.2], 'constraints.u_max': [0.5, 0.5],
              'constraints.tolerance': 1e-9, 'estimator.method': 'paper',
              'estimator.max_cycle_steps': 20, 'normalization.index': 4,
              'demo.q_true': [1.0, 4.0, 2.0, 3.0, 1.0], 'demo.x0': [1.0, 1.0, 1.0],
              'demo.steps': 50, 'demo.noise_std': 0.0, 'demo.seed': 0}
    problem = load_problem(write(tmp_path, params))
    est = problem.estimator()
    assert est.method == 'paper' and est.max_cycle_steps == 20
    assert problem.box is not None and problem.box.tolerance == 1e-9
    norm = load_problem(write(tmp_path, {**{k: v for k, v in BASE.items()
                                            if not k.startswith('normalization')},
                                         'normalization.norm': 5.9}))
    assert norm.normalization.norm == 5.9


def test_node_section_overrides_wildcard(tmp_path: Path) -> None:
    path = tmp_path / 'p.yaml'
    path.write_text(yaml.safe_dump({
        '/**': {'ros__parameters': {'system': {'n': 3, 'm': 2}}},
        'sioc_estimator': {'ros__parameters': {'estimator': {'method': 'paper'}}}}))
    flat = load_params(path, 'sioc_estimator')
    assert flat == {'system.n': 3, 'system.m': 2, 'estimator.method': 'paper'}
    assert 'estimator.method' not in load_params(path)


BAD = [
    ('system.A', [1.0, 2.0], 'expected 9 values'),
    ('system.B', [1.0] * 5, 'expected 6 values'),
    ('system.A', [float('nan')] * 9, 'must be finite'),
    ('system.B', [float('inf')] * 6, 'must be finite'),
    ('system.n', 0, 'must be >= 1'),
    ('system.n', 'three', 'expected an integer'),
    ('system.n', 2.5, 'expected an integer'),
    ('system.A', 'eye', 'expected a list'),
    ('features.kind', 'cubic', 'unknown value'),
    ('normalization.index', 5, 'out of range'),
    ('normalization.index', -1, 'must be >= 0'),
    ('normalization.value', 0.0, 'non-zero'),
    ('estimator.method', 'magic', 'unknown value'),
    ('estimator.max_cycle_steps', 0, 'must be >= 1'),
    ('estimator.gap_min', 1.0, 'must be > 1'),
    ('constraints.u_min', [0.1], 'expected 2 values'),
    ('constraints.tolerance', -1.0, 'must be >= 0'),
    ('constraints.u_min', [float('nan'), 0.0], 'must be finite'),
    ('system.extra', 1, 'unknown key'),
    ('estimatr.method', 'rows', 'unknown key'),
]


@pytest.mark.parametrize('key,value,message', BAD)
def test_bad_value_names_the_key(tmp_path: Path, key: str, value: object,
                                 message: str) -> None:
    with pytest.raises(ConfigError, match=message) as info:
        load_problem(write(tmp_path, {**BASE, key: value}))
    assert info.value.key.startswith(key)
    assert str(info.value).startswith(key)


@pytest.mark.parametrize('missing', ['system.n', 'system.A', 'system.B'])
def test_missing_key(tmp_path: Path, missing: str) -> None:
    params = {k: v for k, v in BASE.items() if k != missing}
    with pytest.raises(ConfigError, match='missing') as info:
        load_problem(write(tmp_path, params))
    assert info.value.key == missing


def test_missing_normalization_and_both(tmp_path: Path) -> None:
    params = {k: v for k, v in BASE.items() if not k.startswith('normalization')}
    with pytest.raises(ConfigError, match='normalization'):
        load_problem(write(tmp_path, params))
    with pytest.raises(ConfigError, match='either'):
        load_problem(write(tmp_path, {**BASE, 'normalization.norm': 1.0}))


def test_bounds_must_be_ordered(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match='u_max'):
        load_problem(write(tmp_path, {**BASE, 'constraints.u_min': [0.0, 0.0],
                                      'constraints.u_max': [1.0, 0.0]}))


def test_demo_section_checked_when_used(tmp_path: Path) -> None:
    # a wrong length is refused by every command (estimate too), naming the key
    with pytest.raises(ConfigError, match='demo.q_true: expected 5 values'):
        load_problem(write(tmp_path, {**BASE, 'demo.q_true': [1.0, 2.0]}))
    # a missing demo section only where it is used (simulate, the demo publisher)
    with pytest.raises(ConfigError, match='demo.x0'):
        load_problem(write(tmp_path, {**BASE, 'demo.q_true': [1.0] * 5})).demo()


def test_unreadable_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match='cannot read'):
        load_problem(tmp_path / 'absent.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    system: {n: 3\n')
    with pytest.raises(ConfigError, match='malformed YAML'):
        load_problem(bad)
    bad.write_text('- just a list\n')
    with pytest.raises(ConfigError, match='mapping'):
        load_problem(bad)
    bad.write_text('other_node:\n  ros__parameters: {a: 1}\n')
    with pytest.raises(ConfigError, match='no'):
        load_problem(bad)


def test_every_key_is_documented() -> None:
    for key in KEYS.values():
        assert (key.doc and key.name.count('.') >= 1) or key.name == 'use_sim_time'


def test_model_and_linear_keys_are_exclusive() -> None:
    with pytest.raises(ConfigError, match='either system.model'):
        problem_from_params({**BASE, 'system.model': 'sioc_core.examples:pendulum'})
    with pytest.raises(ConfigError, match='system.model'):
        problem_from_params({'system.model': 'nope:nothing', 'normalization.index': 0})


def test_key_table_in_the_docs_is_current() -> None:
    from sioc_core.schema import keys_table

    doc = Path(__file__).resolve().parents[3] / 'docs' / 'problem-file.md'
    text = doc.read_text(encoding='utf-8')
    block = text.split('<!-- keys:begin -->\n', 1)[1].split('<!-- keys:end -->', 1)[0]
    assert block == keys_table(KEYS), 'run: .venv/bin/python scripts/keys_table.py'


def test_an_integer_key_refuses_a_float() -> None:
    """``normalization.index: 4.0`` is a float: refused as rclpy refuses a double for an
    integer parameter, naming the key (4 is fine)."""
    with pytest.raises(ConfigError, match=r'normalization.index.*expected an integer, got 4\.0'):
        problem_from_params({**BASE, 'normalization.index': 4.0})
    assert problem_from_params({**BASE, 'normalization.index': 4}).normalization.index == 4
