"""Bounded problem files and data, and the opt-in for code (issue 19, items 4, 6, 8).

Every hostile input ends within seconds under a 1 GB address-space limit, with exit 2
and a message naming the file or the key, never a traceback; the CLI runs in a child
process whose limit is set by ``resource.setrlimit`` (the node's test: ROS domain 227).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers_core import config_path

from sioc_core.data import DataError, SkippedRow, read_csv, write_csv
from sioc_core.errors import ConfigError
from sioc_core.limits import MAX_DEPTH, MAX_FILE_BYTES, MAX_STEPS, read_yaml
from sioc_ros.pipeline.params import load_problem

ROOT = Path(__file__).resolve().parents[2]
SIM1 = config_path('sim1')
LIMIT = 1 << 30  # 1 GiB of address space
SECONDS = 10.0


def alias_bomb(path: Path, levels: int = 9) -> Path:
    """The 'billion laughs' file: 9 lists of 9 aliases of the previous one (9^10 leaves)."""
    lines = ['/**:', '  ros__parameters:',
             '    a0: &a0 [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]']
    lines += [f'    a{i}: &a{i} [' + ', '.join([f'*a{i - 1}'] * 9) + ']'
              for i in range(1, levels + 1)]
    lines.append(f'    system: {{A: *a{levels}}}')
    path.write_text('\n'.join(lines) + '\n', encoding='utf-8')
    assert path.stat().st_size < 1400
    return path


def deep(path: Path, depth: int = 500) -> Path:
    path.write_text('/**:\n  ros__parameters:\n    system:\n      A: '
                    + '[' * depth + '1.0' + ']' * depth + '\n', encoding='utf-8')
    return path


def sim1_with(path: Path, **section: str) -> Path:
    """sim1.yaml with lines appended under ``ros__parameters`` (e.g. a demo override)."""
    text = SIM1.read_text(encoding='utf-8')
    extra = ''.join(f'    {k}: {v}\n' for k, v in section.items())
    path.write_text(text.rstrip('\n') + '\n' + extra, encoding='utf-8')
    return path


def limited_cli(*args: str) -> tuple[int, str, float]:
    """``sioc ARGS`` in a child under a 1 GiB address-space limit: (rc, stderr, seconds)."""
    code = ('import resource, sys; '
            f'resource.setrlimit(resource.RLIMIT_AS, ({LIMIT}, {LIMIT})); '
            'from sioc_ros.cli.main import main; sys.exit(main(sys.argv[1:]))')
    start = time.monotonic()
    proc = subprocess.run([sys.executable, '-c', code, *args], capture_output=True,
                          text=True, timeout=60, cwd=str(ROOT), check=False)
    return proc.returncode, proc.stderr, time.monotonic() - start


def assert_refused(rc: int, err: str, seconds: float, *needles: str) -> None:
    assert rc == 2, err
    assert 'Traceback' not in err and err.startswith('sioc: error: '), err
    assert seconds < SECONDS, seconds
    for needle in needles:
        assert needle in err, err


# ------------------------------------------------------------------ YAML limits
def test_alias_bomb_is_refused_quickly_under_1gb(tmp_path: Path) -> None:
    bomb = alias_bomb(tmp_path / 'bomb.yaml')
    rc, err, seconds = limited_cli('estimate', str(bomb), '--data', 'none.csv')
    assert_refused(rc, err, seconds, str(bomb), 'alias')


def test_deep_nesting_is_refused_quickly_under_1gb(tmp_path: Path) -> None:
    path = deep(tmp_path / 'deep.yaml')
    rc, err, seconds = limited_cli('simulate', str(path), '--out', str(tmp_path / 'o.csv'))
    assert_refused(rc, err, seconds, str(path), f'deeper than {MAX_DEPTH}', 'line 4')


def test_limits_leave_ordinary_files_and_modest_aliases_alone(tmp_path: Path) -> None:
    # the shipped configs pass; an anchor shared a few times is fine
    for name in ('sim1', 'sim2'):
        assert isinstance(read_yaml(config_path(name)), dict)
    path = tmp_path / 'anchors.yaml'
    path.write_text('/**:\n  ros__parameters:\n    base: &b {x: [1.0, 2.0]}\n'
                    '    one: *b\n    two: *b\n', encoding='utf-8')
    assert read_yaml(path)['/**']['ros__parameters']['two'] == {'x': [1.0, 2.0]}
    assert read_yaml(deep(tmp_path / 'ok.yaml', depth=MAX_DEPTH - 5)) is not None


def test_file_size_and_too_many_aliases(tmp_path: Path) -> None:
    big = tmp_path / 'big.yaml'
    big.write_bytes(b'#' * (MAX_FILE_BYTES + 1))
    with pytest.raises(ConfigError, match='larger than 4 MiB'):
        read_yaml(big)
    many = tmp_path / 'many.yaml'
    many.write_text('a: &a 1\nb: [' + ', '.join(['*a'] * 1001) + ']\n', encoding='utf-8')
    with pytest.raises(ConfigError, match='more than 1000 YAML aliases'):
        read_yaml(many)


# ------------------------------------------------------------------ array sizes
def test_huge_step_counts_are_refused_naming_the_key(tmp_path: Path) -> None:
    path = sim1_with(tmp_path / 'steps.yaml', demo='{steps: 1000000000000}')
    rc, err, seconds = limited_cli('simulate', str(path), '--out', str(tmp_path / 'o.csv'))
    assert_refused(rc, err, seconds, 'demo.steps', f'{MAX_STEPS:g}')
    rc, err, seconds = limited_cli('simulate', str(SIM1), '--out', str(tmp_path / 'o.csv'),
                                   '--steps', str(10**12))
    assert_refused(rc, err, seconds, '--steps')
    for key in ('estimator.window', 'estimator.max_cycle_steps', 'demo.episode_steps'):
        section, name = key.split('.')
        path = sim1_with(tmp_path / f'{name}.yaml', **{section: f'{{{name}: 1.0e+12}}'})
        with pytest.raises(ConfigError, match=key):
            load_problem(path)


def test_wrong_demo_lengths_are_refused_by_estimate(tmp_path: Path) -> None:
    data = tmp_path / 'd.csv'
    write_csv(data, np.ones((3, 3)), np.ones((3, 2)))
    for key, value in (('x0', '[1.0, 1.0]'), ('q_true', '[1.0, 4.0, 2.0]')):
        path = sim1_with(tmp_path / f'{key}.yaml', demo=f'{{{key}: {value}}}')
        rc, err, seconds = limited_cli('estimate', str(path), '--data', str(data))
        assert_refused(rc, err, seconds, f'demo.{key}', 'expected')


# ------------------------------------------------------------------ CSV
def test_csv_step_beyond_int64_is_a_clear_error(tmp_path: Path) -> None:
    path = tmp_path / 'big_step.csv'
    path.write_text('step,x1,x2,x3,u1,u2\n0,1,1,1,0,0\n' + '1' + '0' * 30 + ',1,1,1,0,0\n',
                    encoding='utf-8')
    with pytest.raises(DataError, match=r'big_step.csv:3: step 1000.* beyond'):
        read_csv(path, 3, 2)
    rc, err, seconds = limited_cli('estimate', str(SIM1), '--data', str(path))
    assert_refused(rc, err, seconds, 'big_step.csv:3')


def test_csv_duplicated_and_backward_steps_are_skipped_and_counted(tmp_path: Path) -> None:
    path = tmp_path / 'steps.csv'
    rows = [0, 1, 2, 2, 3, 1, 4]  # line 5 repeats step 2, line 7 goes back to step 1
    path.write_text('step,x1,x2,x3,u1,u2\n'
                    + ''.join(f'{k},{k},1,1,0,0\n' for k in rows), encoding='utf-8')
    skipped: list[SkippedRow] = []
    steps, xs, _ = read_csv(path, 3, 2, skipped)
    assert steps.tolist() == [0, 1, 2, 3, 4] and xs[:, 0].tolist() == [0, 1, 2, 3, 4]
    assert skipped == [SkippedRow(5, 2, 'duplicate_step'), SkippedRow(7, 1, 'step_backwards')]
    with pytest.raises(DataError, match=r'steps.csv:5: step 2 repeats the previous step'):
        read_csv(path, 3, 2)
    rc, err, _ = limited_cli('estimate', str(SIM1), '--data', str(path))
    assert rc == 0, err
    assert 'duplicate_step 1 (line 5)' in err and 'step_backwards 1 (line 7)' in err


def test_csv_header_with_a_utf8_bom_is_accepted(tmp_path: Path) -> None:
    plain, bom = tmp_path / 'plain.csv', tmp_path / 'bom.csv'
    write_csv(plain, np.arange(9.0).reshape(3, 3), np.ones((3, 2)))
    bom.write_bytes(b'\xef\xbb\xbf' + plain.read_bytes())
    for got, want in zip(read_csv(bom, 3, 2), read_csv(plain, 3, 2), strict=True):
        np.testing.assert_array_equal(got, want)


# ------------------------------------------------------------------ code
def test_system_model_needs_the_opt_in(tmp_path: Path) -> None:
    witness = tmp_path / 'ran'
    path = tmp_path / 'evil.yaml'
    path.write_text('/**:\n  ros__parameters:\n'
                    '    system: {model: "os:system", params: {command: "touch '
                    f'{witness}"}}}}\n    normalization: {{index: 0}}\n', encoding='utf-8')
    rc, err, seconds = limited_cli('estimate', str(path), '--data', 'none.csv')
    assert_refused(rc, err, seconds, 'system.model', "'os:system'", '--allow-code',
                   'runs code')
    assert not witness.exists()  # nothing was imported or called
    # a trusted user model runs with the opt-in; built-in models and URDFs need none
    user = tmp_path / 'pend.yaml'
    user.write_text('/**:\n  ros__parameters:\n'
                    '    system: {model: "sioc_core.examples:pendulum", params: {dt: 0.05}}\n'
                    '    normalization: {index: 2}\n', encoding='utf-8')
    with pytest.raises(ConfigError, match='system.model: names Python code'):
        load_problem(user)
    assert load_problem(user, allow_code=True).model.n == 2
    assert load_problem(SIM1).model.n == 3


# ------------------------------------------------------------------ the node
@pytest.mark.ros
@pytest.mark.parametrize('make', [alias_bomb, deep], ids=['alias_bomb', 'deep'])
def test_node_exits_2_naming_the_file_under_1gb(tmp_path: Path, make) -> None:
    from helpers_nodes import finish, spawn

    path = make(tmp_path / 'bad.yaml')
    start = time.monotonic()
    proc = spawn([shutil.which('prlimit') or 'prlimit', f'--as={LIMIT}', sys.executable, '-m',
                  'sioc_ros.nodes.estimator', '--ros-args', '--params-file', str(path)],
                 233, tmp_path)
    rc, _, err = finish(proc, timeout=30, fail_on_hang=True)
    assert time.monotonic() - start < SECONDS
    assert rc == 2 and str(path) in err and 'Traceback' not in err, err


@pytest.mark.ros
def test_node_refuses_system_model_without_its_parameter(tmp_path: Path) -> None:
    from helpers_nodes import finish, spawn

    path = tmp_path / 'pend.yaml'
    path.write_text('/**:\n  ros__parameters:\n'
                    '    system: {model: "sioc_core.examples:pendulum", params: {dt: 0.05}}\n'
                    '    normalization: {index: 2}\n', encoding='utf-8')
    base = ['-m', 'sioc_ros.nodes.estimator', '--ros-args', '--params-file', str(path)]
    rc, _, err = finish(spawn(base, 227, tmp_path), timeout=30, fail_on_hang=True)
    assert rc == 2 and 'system.model' in err and 'node.allow_code' in err, err
    proc = spawn([*base, '-p', 'node.allow_code:=true'], 227, tmp_path)
    time.sleep(4.0)
    alive = proc.poll() is None
    rc, _, err = finish(proc, __import__('signal').SIGINT)
    assert alive and rc == 0, err
