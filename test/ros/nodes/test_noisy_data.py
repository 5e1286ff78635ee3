"""Noisy data over real DDS (domains 204-207): the uncertainty on the wire, changing weights.

- the estimator node, told the noise (``-p noise.state_std … control_std``), publishes
  ``~/weights``, ``~/weights_std`` and ``~/weights_covariance`` with the very numbers of
  the core run on the pairs it received; diagnostics carry the std and the change count;
- the demo publisher switches its weights mid-run (``demo.q_switch``): the estimator
  flags the change in its records and diagnostics and converges to the new weights;
- the main job with ``--noise`` (LQR and UR5) prints ``q̂ ± 1.96·std`` and exits 0.
"""

from __future__ import annotations

import itertools
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers_nodes import (
    CONFIG,
    ROOT,
    Capture,
    RosNode,
    finish,
    node_cmd,
    spawn,
)

from sioc_ros.cli.demo import noise_args, noise_params
from sioc_ros.cli.rosenv import ros_env
from sioc_ros.pipeline.demo_data import consistency
from sioc_ros.pipeline.params import load_problem, problem_from_params

pytestmark = pytest.mark.ros


SIM1 = CONFIG / 'sim1.yaml'
Q_SWITCH = [3.0, 1.0, 1.0, 1.0, 1.0]


def labels_from_gaps(stamps, gap_ns):
    """Step labels: +1 per pair, +2 across a gap above ``gap_ns`` (a break for batch)."""
    labels = [0]
    for a, b in itertools.pairwise(stamps):
        labels.append(labels[-1] + (2 if b - a > gap_ns else 1))
    return labels


def live_run(domain, tmp_path, overrides, steps, rate=100.0):
    """Estimator and demo_lqr on sim 1 with ``overrides`` (``-p`` pairs) for both."""
    args = [a for key, value in overrides.items() for a in ('-p', f'{key}:={value}')]
    ros = RosNode('noise_capture', domain, tmp_path)
    cap = Capture(ros)
    est = spawn(node_cmd('nodes.estimator', SIM1, '-p', 'diagnostics.period:=0.2', *args),
                domain, tmp_path)
    demo = None
    try:
        assert cap.wait_estimator(ros), 'the estimator did not come up'
        demo = spawn(node_cmd('nodes.demo_lqr', SIM1, *args, '-p', f'demo.max_steps:={steps}',
                              '-p', f'demo.rate:={rate}', '-p', 'demo.wait_for_subscribers:=2'),
                     domain, tmp_path)
        assert ros.spin_until(lambda: demo.poll() is not None, 40), 'demo did not finish'
        assert ros.spin_until(lambda: len(cap.dims) >= steps, 10), len(cap.dims)
        n_diag = len(cap.diags)
        assert ros.spin_until(lambda: len(cap.diags) >= n_diag + 2, 10)
    finally:
        ros.close()
        rc_demo, _, err_demo = finish(demo) if demo is not None else (0, '', '')
        rc_est, _, err_est = finish(est, signal.SIGINT)
    assert rc_demo == 0, err_demo
    assert rc_est == 0, err_est
    assert 'Traceback' not in err_est + err_demo
    return cap


def core_records(problem, cap, rate):
    """The core's records on exactly the pairs the node saw (holes as breaks)."""
    xs = np.array([x for _, x in cap.states])
    us = np.array([u for _, u in cap.controls])
    labels = labels_from_gaps([s for s, _ in cap.states], 1.5e9 / rate)
    est = problem.estimator()
    records, last = [], None
    for i, (k, x, u) in enumerate(zip(labels, xs, us, strict=True)):
        if last is not None and k != last + 1:
            est.break_sequence()
        last = k
        records.append(est.update(x, u, step=i))  # the node labels pairs by their count
    return records


def noisy_problem(sigma, **demo):
    """Sim 1 with the demo overrides and the noise section the demo's --noise gives."""
    base = load_problem(SIM1)
    flat = {**base.params, **demo}
    extra = noise_args(problem_from_params(flat), sigma)
    return problem_from_params({**flat, **noise_params(extra)}), noise_params(extra)


def _as_param(value):
    return '[' + ', '.join(f'{v:.9e}' for v in value) + ']' if isinstance(value, list) else value


def test_node_publishes_std_and_covariance_of_the_core_run(tmp_path):
    """Noisy sim 1: weights, std and covariance as the core's on the same pairs, latched."""
    rate, steps = 100.0, 70
    demo = {'demo.episode_steps': 30}
    problem, noise = noisy_problem(1e-3, **demo)
    assert problem.method == 'noisy'  # the noise section makes it the default
    cap = live_run(204, tmp_path, {**demo, **{k: _as_param(v) for k, v in noise.items()}},
                   steps, rate)
    assert len(cap.states) == len(cap.controls) == steps == len(cap.dims)
    records = core_records(problem, cap, rate)
    size = problem.model.n + problem.model.n_f
    assert cap.dims == [size if r.dim is None else r.dim for r in records]
    identified = [r for r in records if r.identified]
    assert len(identified) >= 40
    assert len(cap.weights) == len(cap.stds) == len(cap.covs) == len(identified)
    n_f = problem.model.n_f
    for w, s, c, rec in zip(cap.weights, cap.stds, cap.covs, identified, strict=True):
        np.testing.assert_allclose(w.data, rec.weights, rtol=1e-12, atol=0.0)
        np.testing.assert_allclose(s.data, rec.std, rtol=1e-12, atol=0.0)
        np.testing.assert_allclose(np.reshape(c.data, (n_f, n_f)), rec.covariance,
                                   rtol=1e-12, atol=1e-300)
    last = identified[-1]
    assert last.std[4] == 0.0 and np.all(last.std[:4] > 0.0)  # the known element: 0
    # layouts: the std as ~/weights, the covariance n_f x n_f, then the labels
    labels = problem.model.labels
    assert [(d.label, d.size, d.stride) for d in cap.stds[-1].layout.dim] == [
        ('q', n_f, n_f), *[(label, 1, 1) for label in labels]]
    assert [(d.label, d.size, d.stride) for d in cap.covs[-1].layout.dim] == [
        ('row', n_f, n_f * n_f), ('column', n_f, n_f), *[(label, 1, 1) for label in labels]]
    # the truth is within the final uncertainty (χ² at 1e-3)
    ok, d2, dof, _limit = consistency(last.weights, problem.demo().q_true, last.covariance)
    assert ok and dof == 4, d2
    # diagnostics: the std of the latest estimate, no change, the record's reason
    values, status = cap.last_diag(': estimate')
    np.testing.assert_allclose([float(v) for v in values['std'].split()], records[-1].std,
                               rtol=1e-11)
    np.testing.assert_allclose([float(v) for v in values['weights'].split()],
                               records[-1].weights, rtol=1e-11)
    assert values['changes'] == '0' and values['last_change'] == ''
    assert values['reason'] == records[-1].reason
    assert values['identifications'] == str(len(identified))
    assert status.level == b'\x00'


def test_a_weight_switch_is_flagged_and_the_new_weights_reached(tmp_path):
    """demo_lqr switches q mid-episode at pair 70: one change, then the new q."""
    rate, steps, switch = 100.0, 130, 70
    demo = {'demo.episode_steps': 30, 'demo.q_switch': Q_SWITCH, 'demo.switch_step': switch}
    problem, noise = noisy_problem(1e-3, **demo)
    cap = live_run(205, tmp_path, {k: _as_param(v) for k, v in {**demo, **noise}.items()},
                   steps, rate)
    # the publisher said so: true_weights again, with the new weights
    assert [list(t.data) for t in cap.truth] == [list(problem.demo().q_true), Q_SWITCH]
    records = core_records(problem, cap, rate)
    changes = [r for r in records if r.change is not None]
    assert len(changes) == 1
    change = changes[0]
    assert switch <= change.change <= change.step <= switch + 5  # flagged within 5 pairs
    assert change.weights is None and not change.identified  # the stale estimate withdrawn
    assert change.reason == f'change detected: restarted from step {change.change}'
    # ~/weights: the node published exactly the core's estimates, before and after
    identified = [r for r in records if r.identified]
    assert len(cap.weights) == len(cap.stds) == len(identified)
    for w, rec in zip(cap.weights, identified, strict=True):
        np.testing.assert_allclose(w.data, rec.weights, rtol=1e-12, atol=0.0)
    before = [r for r in identified if r.step < change.step]
    assert consistency(before[-1].weights, problem.demo().q_true, before[-1].covariance)[0]
    final = np.array(cap.weights[-1].data)
    C = np.reshape(cap.covs[-1].data, (5, 5))
    ok, d2, _dof, limit = consistency(final, np.array(Q_SWITCH), C)
    assert ok, (d2, limit)  # the new weights, within their uncertainty
    assert consistency(final, problem.demo().q_true, C)[1] > 1e4 * limit  # not the old ones
    # diagnostics: the count, where it restarted, the record that said so
    values, _status = cap.last_diag(': estimate')
    assert values['changes'] == '1'
    assert values['last_change'] == str(change.change)
    assert values['last_change_at'] == str(change.step)
    assert values['last_change_reason'] == change.reason


def _demo(args, domain, tmp_path, timeout=180):
    env = ros_env(domain, str(tmp_path / 'log'))
    return subprocess.run([sys.executable, '-m', 'sioc_ros.cli.demo', *args,
                           '--figures', str(tmp_path / 'fig')], env=env, cwd=str(ROOT),
                          capture_output=True, text=True, timeout=timeout, check=False)


def _final_lines(out, labels):
    rows = {}
    for line in out.splitlines():
        parts = line.split()
        if parts and parts[0] in labels and '±' in parts:
            rows[parts[0]] = parts
    return rows


@pytest.mark.slow
def test_main_job_with_noise_prints_the_uncertainty_and_is_consistent(tmp_path):
    """``python -m sioc_ros.cli.demo --noise 1e-3``: q̂ ± 1.96 std per weight, exit 0."""
    proc = _demo(['--noise', '1e-3', '--steps', '100', '--rate', '100'], 206, tmp_path)
    out = proc.stdout
    assert proc.returncode == 0, out + proc.stderr
    assert 'estimator method noisy' in out
    assert 'noise.state_std:=[' in out and 'noise.control_std:=[' in out
    assert 'pairs processed: 100 of 100' in out
    assert 'exit codes: demo_lqr 0, estimator 0' in out
    labels = load_problem(CONFIG / 'demo.yaml').model.labels
    rows = _final_lines(out, labels)
    assert sorted(rows) == sorted(labels)
    assert rows['u2^2'][-1] == 'known'
    for label in labels[:4]:
        value, half = float(rows[label][1]), float(rows[label][3])
        truth = float(rows[label][5])
        assert half > 0.0 and abs(value - truth) <= 4.0 / 1.96 * half  # within 4 std
    line = next(x for x in out.splitlines() if x.startswith('consistency:'))
    assert line.endswith(': consistent') and 'on 4 free weights' in line
    assert (tmp_path / 'fig' / 'demo_live.png').stat().st_size > 10_000


@pytest.mark.slow
def test_robot_demo_with_noise_keeps_up_and_is_consistent(tmp_path):
    """``--robot ur5 --noise 1e-3`` at the planner's 100 Hz: no pair lost, exit 0."""
    proc = _demo(['--robot', 'ur5', '--noise', '1e-3', '--steps', '200'], 207, tmp_path)
    out = proc.stdout
    assert proc.returncode == 0, out + proc.stderr
    assert '200 pairs at 100 Hz' in out and 'estimator method noisy' in out
    assert 'pairs processed: 200 of 200' in out
    line = next(x for x in out.splitlines() if x.startswith('consistency:'))
    assert line.endswith(': consistent') and 'on 18 free weights' in line
    assert 'estimator lag behind the publisher' in out  # measured, not judged here
    assert Path(tmp_path / 'fig' / 'demo_ur5.png').stat().st_size > 10_000


@pytest.mark.parametrize(('module', 'config', 'args', 'key'), [
    ('robot_planner', CONFIG / 'ur5.yaml',
     ['-p', 'demo.q_switch:=[' + ', '.join(['1.0'] * 19) + ']', '-p', 'demo.switch_step:=10'],
     'demo.q_switch'),
    ('demo_lqr', SIM1, ['-p', 'demo.switch_step:=10'], 'demo.q_switch'),
    ('demo_lqr', SIM1, ['-p', 'demo.q_switch:=[1.0, 2.0]', '-p', 'demo.switch_step:=10'],
     'demo.q_switch'),
    ('estimator', SIM1, ['-p', 'noise.state_std:=[1.0e-3, 2.0e-3]',
                         '-p', 'noise.control_std:=1.0e-3'], 'noise.state_std'),
])
def test_bad_switch_or_noise_parameters_exit_2_naming_the_key(module, config, args, key,
                                                              tmp_path):
    proc = spawn(node_cmd(f'nodes.{module}', config, *args), 208, tmp_path)
    rc, out, err = finish(proc, timeout=60, fail_on_hang=True)
    assert rc == 2, out + err
    assert f'bad parameter {key}' in out + err
    assert 'Traceback' not in out + err
