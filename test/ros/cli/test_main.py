"""The ``sioc`` command line: simulate → CSV → estimate round trip, paper, exit codes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sioc_core.paper import config_path

SIOC = [sys.executable, '-m', 'sioc_ros.cli']


def run(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run([*SIOC, *args], capture_output=True, text=True, timeout=300,
                          check=False)
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


def test_simulate_csv_header_and_rows(tmp_path: Path) -> None:
    out = tmp_path / 'traj.csv'
    run('simulate', str(config_path('sim1')), '--steps', '30', '--x0', '2,-1,0.5',
        '--out', str(out))
    lines = out.read_text().splitlines()
    assert lines[0] == 'step,x1,x2,x3,u1,u2'
    assert len(lines) == 31
    first = [float(v) for v in lines[1].split(',')]
    assert first[:4] == [0.0, 2.0, -1.0, 0.5]


def test_estimate_jsonl_round_trip(tmp_path: Path) -> None:
    out = tmp_path / 'traj.csv'
    run('simulate', str(config_path('sim1')), '--out', str(out))
    proc = run('estimate', str(config_path('sim1')), '--data', str(out))
    records = [json.loads(line) for line in proc.stdout.splitlines()]
    assert len(records) == 50
    required = {'step', 'action', 'dim', 'identified', 'weights', 'stats', 'steps_in_cycle'}
    assert all(required <= set(r) for r in records)
    assert [r['step'] for r in records] == list(range(50))
    assert records[0]['weights'] is None and records[0]['dim'] is None
    assert [r['dim'] for r in records[1:6]] == [5, 4, 3, 2, 1]
    assert records[5]['identified'] and records[5]['stats']['sigma_ratio'] > 1e3
    q = np.array([1.0, 4.0, 2.0, 3.0, 1.0])
    ids = [r for r in records if r['identified']]
    assert all(np.linalg.norm(np.array(r['weights']) - q) / np.linalg.norm(q) < 1e-7
               for r in ids)
    assert all(r['action'] in ('intersect', 'reinit', 'skip') for r in records)
    # weights carry the latest estimate on the steps in between
    assert records[6]['weights'] == records[5]['weights'] and not records[6]['identified']


def test_estimate_table_and_method(tmp_path: Path) -> None:
    out = tmp_path / 'traj.csv'
    run('simulate', str(config_path('sim2')), '--out', str(out))
    proc = run('estimate', str(config_path('sim2')), '--data', str(out), '--format', 'table',
               '--method', 'paper')
    assert 'skip' in proc.stdout and 'reinit' in proc.stdout
    assert proc.stdout.splitlines()[0].split()[4] == 'sigma_ratio'  # the paper's statistic
    assert proc.stdout.splitlines()[-1].startswith('labels: x1^2')


def test_paper_reproduction_writes_figures(tmp_path: Path) -> None:
    proc = run('paper', 'sim2', '--plot', str(tmp_path))
    assert 'steps per cycle: max 2' in proc.stdout
    for fig in ('states', 'controls', 'dims', 'weights', 'error'):
        png = tmp_path / f'sim2_{fig}.png'
        assert png.stat().st_size > 5000
        assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


@pytest.mark.parametrize('content,needle', [
    ('/**:\n  ros__parameters:\n    system: {n: 3, m: 2, A: [1.0], B: [1.0]}\n'
     '    normalization: {index: 0}\n', 'system.A'),
    ('/**:\n  ros__parameters: [\n', 'malformed YAML'),
    ('/**:\n  ros__parameters:\n    features: {kind: cubic}\n', 'features.kind'),
])
def test_bad_problem_file_exits_2(tmp_path: Path, content: str, needle: str) -> None:
    bad = tmp_path / 'bad.yaml'
    bad.write_text(content)
    data = tmp_path / 'x.csv'
    data.write_text('step,x1\n')
    for args in (('simulate', str(bad), '--out', str(tmp_path / 'o.csv')),
                 ('estimate', str(bad), '--data', str(data))):
        proc = run(*args, check=False)
        assert proc.returncode == 2
        assert needle in proc.stderr and 'Traceback' not in proc.stderr
        assert proc.stderr.startswith('sioc: error:')


def test_bad_data_file_exits_2(tmp_path: Path) -> None:
    data = tmp_path / 'x.csv'
    data.write_text('step,x1,x2,x3,u1\n0,1,2,3,4\n')
    proc = run('estimate', str(config_path('sim1')), '--data', str(data), check=False)
    assert proc.returncode == 2 and 'header must be' in proc.stderr
    proc = run('estimate', str(config_path('sim1')), '--data', str(tmp_path / 'none.csv'),
               check=False)
    assert proc.returncode == 2 and 'Traceback' not in proc.stderr


def test_simulate_user_model(tmp_path: Path) -> None:
    cfg = tmp_path / 'pend.yaml'
    cfg.write_text('/**:\n  ros__parameters:\n'
                   '    system: {model: "sioc_core.examples:pendulum", params: {dt: 0.05}}\n'
                   '    normalization: {index: 2}\n'
                   '    demo: {q_true: [2.0, 0.5, 1.0], x0: [1.5, 0.0], steps: 30}\n')
    out = tmp_path / 'p.csv'
    run('simulate', str(cfg), '--out', str(out), '--allow-code')
    assert out.read_text().splitlines()[0] == 'step,x1,x2,u1'
    proc = run('estimate', str(cfg), '--data', str(out), '--allow-code')
    ids = [json.loads(line) for line in proc.stdout.splitlines()]
    ids = [r for r in ids if r['identified']]
    assert ids and max(abs(r['weights'][0] - 2.0) for r in ids) < 1e-6


LATE_SIGNAL = """
import os, signal, sys
from sioc_ros.cli.main import {entry}
code = {entry}(['simulate', sys.argv[1], '--out', sys.argv[2]])
os.kill(os.getpid(), signal.SIGINT)  # a second Ctrl-C once the command has cleaned up
os.kill(os.getpid(), signal.SIGTERM)
print('alive', code, flush=True)
"""


@pytest.mark.parametrize(('entry', 'survives'), [('console', True), ('main', False)])
def test_a_late_signal_after_the_command_is_ignored_only_by_the_console(
        tmp_path: Path, entry: str, survives: bool) -> None:
    """The console script ignores signals once its command is done (the process ends);
    :func:`main` called in a process of its own puts the caller's handlers back."""
    proc = subprocess.run([sys.executable, '-c', LATE_SIGNAL.format(entry=entry),
                           str(config_path('sim1')), str(tmp_path / 'x.csv')],
                          capture_output=True, text=True, timeout=120, check=False)
    if survives:
        assert proc.returncode == 0 and proc.stdout.split() == ['alive', '0'], proc.stderr
    else:  # Python's default SIGINT handler is back: KeyboardInterrupt
        assert proc.returncode != 0 and 'KeyboardInterrupt' in proc.stderr
