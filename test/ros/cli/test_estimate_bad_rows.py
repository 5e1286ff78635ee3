"""Bad rows offline are handled like bad messages live: skipped, counted, no traceback.

``sioc estimate`` on a CSV or a bag with NaN, Inf or an absurd magnitude in a sample:
the sample is left out (its step is missing, so the sequence breaks there), one
``sioc: warning:`` line on stderr counts it, the exit code is 0; ``--strict`` refuses
the file instead (exit 2, naming the line or message).
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from sioc_core.data import MAX_MAGNITUDE, write_csv
from sioc_core.paper import config_path
from sioc_core.problem import load_problem
from sioc_core.simulate import dlqr_gain, simulate_lqr
from sioc_ros.pipeline import bag
from sioc_ros.pipeline.convert import MAX_MAGNITUDE as NODE_LIMIT

SIM1 = str(config_path('sim1'))
BAD = {7: ('x2', float('nan')), 15: ('u1', float('inf')), 23: ('x1', 1e200)}


@pytest.fixture(scope='module')
def data():
    problem = load_problem(SIM1)
    xs, us = simulate_lqr(problem.linear, dlqr_gain(problem.linear, problem.demo().q_true),
                          np.array([1.0, -0.5, 0.8]), 40, problem.box)
    xs, us = xs.copy(), us.copy()
    for step, (name, value) in BAD.items():
        arr, i = (xs, int(name[1]) - 1) if name[0] == 'x' else (us, int(name[1]) - 1)
        arr[step, i] = value
    return problem, xs, us


def sioc(*args):
    return subprocess.run([sys.executable, '-m', 'sioc_ros.cli', *args], capture_output=True,
                          text=True, timeout=120, check=False)


def check_records(proc, problem):
    assert proc.returncode == 0, proc.stderr
    assert 'Traceback' not in proc.stderr
    records = [json.loads(line) for line in proc.stdout.splitlines()]
    steps = [r['step'] for r in records]
    assert steps == [k for k in range(40) if k not in BAD]
    for k in BAD:  # the pair after each bad one starts a new sequence
        after = records[steps.index(k + 1)]
        assert after['dim'] is None and after['steps_in_cycle'] <= 1
    q = problem.demo().q_true
    ids = [np.array(r['weights']) for r in records if r['identified']]
    assert ids and max(np.linalg.norm(w - q) / np.linalg.norm(q) for w in ids) < 1e-6
    return records


def test_limits_agree():
    assert MAX_MAGNITUDE == NODE_LIMIT


def test_csv_bad_rows_skipped_counted(data, tmp_path):
    problem, xs, us = data
    path = tmp_path / 'bad.csv'
    write_csv(path, xs, us)
    proc = sioc('estimate', SIM1, '--data', str(path))
    check_records(proc, problem)
    # lines: header is line 1, step k is line k + 2
    assert proc.stderr.strip() == (
        f'sioc: warning: {path}: 37 pairs; dropped: non_finite 2 (lines 9, 17), '
        'absurd_magnitude 1 (line 25); the sequence breaks at each')
    strict = sioc('estimate', SIM1, '--data', str(path), '--strict')
    assert strict.returncode == 2 and strict.stdout == '' and 'Traceback' not in strict.stderr
    assert strict.stderr.strip() == (f'sioc: error: {path}:9: step 7 has NaN or Inf '
                                     '(non_finite)')


def test_bag_bad_messages_skipped_counted(data, tmp_path):
    problem, xs, us = data
    path = tmp_path / 'bad.mcap'
    bag.write_trajectory(path, xs, us, layout=bag.BagLayout(period=0.02))
    proc = sioc('estimate', SIM1, '--data', str(path))
    check_records(proc, problem)
    # the partner of each rejected message then waits in vain: dropped as unpaired, as
    # the node does
    assert proc.stderr.strip() == (
        f'sioc: warning: {path}: 37 pairs; dropped: absurd_magnitude 1, non_finite 2, '
        'unpaired_control 2, unpaired_state 1, missing steps 3')
    strict = sioc('estimate', SIM1, '--data', str(path), '--strict')
    assert strict.returncode == 2 and strict.stdout == '' and 'Traceback' not in strict.stderr
    assert strict.stderr.startswith(f'sioc: error: {path}: state message ')
    assert 'non_finite: position contains NaN or Inf' in strict.stderr


def test_nothing_usable_exit_2(tmp_path):
    path = tmp_path / 'all_bad.csv'
    write_csv(path, np.full((3, 3), np.nan), np.zeros((3, 2)))
    proc = sioc('estimate', SIM1, '--data', str(path))
    assert proc.returncode == 2 and 'Traceback' not in proc.stderr
    assert proc.stderr.strip() == (f'sioc: error: {path}: no usable row (dropped: '
                                   'non_finite 3 (lines 2, 3, 4))')
