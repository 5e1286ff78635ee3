"""The ``demo_lqr`` publisher and the main job over real DDS (domains 120-126)."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers_nodes import (
    CONFIG,
    ROOT,
    RosNode,
    deep_qos,
    finish,
    latched_qos,
    node_cmd,
    rel_err,
    spawn,
    stamp_of,
    wait_heard,
)

from sioc_core.problem import load_problem
from sioc_core.simulate import clip, dlqr_gain, simulate_lqr
from sioc_ros.cli.rosenv import ros_env
from sioc_ros.nodes.demo_lqr import hole_ticks

pytestmark = pytest.mark.ros

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray, UInt32  # noqa: E402

SIM1 = CONFIG / 'sim1.yaml'
SIM2 = CONFIG / 'sim2.yaml'


def run_demo(domain, tmp_path, config, mode, *extra, steps=45):
    """Run the publisher to completion; capture (stamp|publish time, x, u) and the truth."""
    ros = RosNode('demo_capture', domain, tmp_path)
    states, controls, truth = [], [], []
    msg_type = JointState if mode == 'stamped' else Float64MultiArray

    def on_state(msg, info):
        if mode == 'stamped':
            states.append((stamp_of(msg.header), list(msg.position), list(msg.velocity),
                           list(msg.name)))
        else:
            states.append((info['source_timestamp'], list(msg.data), [], []))

    def on_control(msg, info):
        if mode == 'stamped':
            controls.append((stamp_of(msg.header), list(msg.effort), list(msg.name)))
        else:
            controls.append((info['source_timestamp'], list(msg.data), []))

    ros.node.create_subscription(msg_type, '/state', on_state, deep_qos())
    ros.node.create_subscription(msg_type, '/control', on_control, deep_qos())
    ros.node.create_subscription(Float64MultiArray, '/true_weights', truth.append,
                                 latched_qos())
    demo = spawn(node_cmd('nodes.demo_lqr', config, '-p', f'input.mode:={mode}',
                          '-p', f'demo.max_steps:={steps}', '-p', 'demo.rate:=200.0',
                          '-p', 'demo.wait_for_subscribers:=1', *extra), domain, tmp_path)
    try:
        assert ros.spin_until(lambda: demo.poll() is not None, 40)
        ros.spin_until(lambda: len(controls) >= steps and truth, 5)
    finally:
        ros.close()
        rc, out, err = finish(demo)
    assert rc == 0, err
    assert 'Traceback' not in out + err
    return states, controls, truth


def test_publishes_closed_loop_lqr_with_holes_at_reexcitation(tmp_path):
    """sim 2 (box u >= -0.2): u = clip(-K x), x+ = A x + B u, holes before new x0."""
    problem = load_problem(SIM2)
    model, demo = problem.linear, problem.demo()
    K = dlqr_gain(model, demo.q_true)
    states, controls, truth = run_demo(120, tmp_path, SIM2, 'stamped',
                                       '-p', 'demo.episode_steps:=20')
    assert len(states) == len(controls) == 45
    stamps = [s[0] for s in states]
    assert stamps == [c[0] for c in controls]
    period = 5_000_000  # 200 Hz
    gaps = np.diff(stamps)
    hole = (hole_ticks(1.5) + 1) * period
    assert set(gaps[[19, 39]]) == {hole}  # before each new x0
    assert set(np.delete(gaps, [19, 39])) == {period}
    xs = np.array([s[1] for s in states])
    us = np.array([c[1] for c in controls])
    assert states[0][3] == ['x1', 'x2', 'x3'] and controls[0][2] == ['u1', 'u2']
    np.testing.assert_array_equal(xs[0], demo.x0)
    for k in range(45):
        np.testing.assert_allclose(us[k], clip(-K @ xs[k], problem.box), rtol=0, atol=1e-15)
        if k + 1 < 45 and k not in (19, 39):
            np.testing.assert_allclose(xs[k + 1], model.A @ xs[k] + model.B @ us[k],
                                       rtol=0, atol=1e-14)
    assert np.any(us <= -0.2 + 1e-12)  # the constraint was active on some steps
    for k in (20, 40):  # new random x0 of the same norm
        assert np.linalg.norm(xs[k]) == pytest.approx(np.linalg.norm(demo.x0), rel=1e-12)
    assert np.array_equal(truth[-1].data, demo.q_true)
    assert [d.label for d in truth[-1].layout.dim[1:]] == model.labels


def test_array_mode_with_noise(tmp_path):
    """Float64MultiArray pairs; the noise is on the published values only."""
    problem = load_problem(SIM1)
    model, demo = problem.linear, problem.demo()
    K = dlqr_gain(model, demo.q_true)
    sigma = 1e-3
    states, controls, _ = run_demo(121, tmp_path, SIM1, 'array', '-p',
                                   f'demo.noise_std:={sigma}', '-p', 'demo.episode_steps:=0',
                                   steps=40)
    assert len(states) == len(controls) == 40
    xs_true, us_true = simulate_lqr(model, K, demo.x0, 40)
    dx = np.array([s[1] for s in states]) - xs_true
    du = np.array([c[1] for c in controls]) - us_true
    noise = np.concatenate((dx.ravel(), du.ravel()))
    assert 0.7 * sigma < noise.std() < 1.3 * sigma
    assert abs(noise.mean()) < 4 * sigma / np.sqrt(noise.size)


def test_velocity_states_end_to_end(tmp_path):
    """input.velocity: position + velocity halves of the state, estimator and publisher."""
    config = tmp_path / 'cart.yaml'
    config.write_text("""/**:
  ros__parameters:
    system: {n: 2, m: 1, A: [1.0, 0.1, 0.0, 1.0], B: [0.005, 0.1]}
    normalization: {index: 2, value: 1.0}
    input: {velocity: true}
    demo: {q_true: [2.0, 0.5, 1.0], x0: [1.0, -0.5], episode_steps: 15}
""")
    domain = 122
    ros = RosNode('velocity_capture', domain, tmp_path)
    weights, dims, states = [], [], []
    dim_sub = ros.node.create_subscription(UInt32, '/sioc_estimator/intersection_dim',
                                           lambda m: dims.append(m.data), deep_qos())
    ros.node.create_subscription(Float64MultiArray, '/sioc_estimator/weights',
                                 weights.append, latched_qos())
    ros.node.create_subscription(JointState, '/state', states.append, deep_qos())
    controls = []  # the publisher waits for two subscribers on each topic
    ros.node.create_subscription(JointState, '/control', controls.append, deep_qos())
    diags = []
    ros.node.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 10)
    est = spawn(node_cmd('nodes.estimator', config), domain, tmp_path)
    assert ros.spin_until(lambda: dim_sub.get_publisher_count() >= 1, 30)
    # volatile: the estimator's side must match us before pairs flow (a message proves it)
    assert wait_heard(ros, diags)
    demo = spawn(node_cmd('nodes.demo_lqr', config, '-p', 'demo.max_steps:=40',
                          '-p', 'demo.rate:=100.0', '-p', 'demo.wait_for_subscribers:=2'),
                 domain, tmp_path)
    try:
        assert ros.spin_until(lambda: demo.poll() is not None, 40)
        assert ros.spin_until(lambda: len(dims) >= 40, 10)
    finally:
        ros.close()
        rc_demo, _, err_demo = finish(demo)
        rc_est, _, err_est = finish(est, signal.SIGINT)
    assert rc_demo == 0 and rc_est == 0, err_demo + err_est
    assert list(states[0].position) == [1.0] and list(states[0].velocity) == [-0.5]
    assert weights and max(rel_err(w.data, [2.0, 0.5, 1.0]) for w in weights) <= 1e-6


@pytest.mark.slow
def test_main_job_runs_and_cleans_up(tmp_path):
    """``python -m sioc_ros.cli.demo`` (what scripts/demo.sh runs) ends by itself, exit 0."""
    env = ros_env(123, str(tmp_path / 'log'))
    proc = subprocess.run([sys.executable, '-m', 'sioc_ros.cli.demo', '--steps', '40',
                           '--rate', '100', '--figures', str(tmp_path / 'fig')],
                          env=env, cwd=str(ROOT), capture_output=True, text=True, timeout=120,
                          check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out = proc.stdout
    assert 'ROS_DOMAIN_ID=123' in out and 'discovery LOCALHOST' in out
    assert sum(line.startswith('step ') for line in out.splitlines()) == 40, out
    assert 'step    5  dim 1' in out
    # each estimate is printed with its own step (from ~/estimate), a step whose dim is 1
    dims = {int(line.split()[1]): int(line.split()[3]) for line in out.splitlines()
            if line.startswith('step ')}
    est_steps = [int(line.split('(step')[1].split(')')[0]) for line in out.splitlines()
                 if line.lstrip().startswith('q̂ (step')]
    assert est_steps and all(dims[k] == 1 for k in est_steps), out
    assert est_steps == sorted(est_steps)
    assert 'pairs processed: 40 of 40' in out
    assert 'exit codes: demo_lqr 0, estimator 0' in out
    final = [line for line in out.splitlines() if line.startswith('relative error: final')]
    assert final and float(final[0].split()[3].rstrip(',')) <= 1e-6
    assert (tmp_path / 'fig' / 'demo_live.png').stat().st_size > 10_000
    # both node processes ended (and were reaped)
    pids = [int(w) for w in out.split('processes ended: ')[1].splitlines()[0].replace(',', ' ')
            .split() if w.isdigit()]
    assert len(pids) == 2
    assert not any(Path(f'/proc/{pid}').exists() for pid in pids)
