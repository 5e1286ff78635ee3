"""The ``robot_planner`` node over DDS: it publishes what it planned (domains 201, 204-207).

A plain rclpy subscriber in this process receives ``joint_states`` from the node (a child
process, network rule), and the test checks the messages against Crocoddyl re-planned
here: every joint present once, names shuffled, stamps at ``dt`` with holes between
episodes, states and torques equal to the FDDP optimum from each episode's start.
"""

from __future__ import annotations

import shutil
import signal
from pathlib import Path

import numpy as np
import pytest
from helpers_nodes import (
    CONFIG,
    RosNode,
    deep_qos,
    finish,
    latched_qos,
    node_cmd,
    spawn,
    stamp_of,
)

from sioc_core import SIOC, batch
from sioc_core.problem import load_problem
from sioc_core.robots import URDFModel, example_urdf, plan_episode
from sioc_ros.nodes.demo_lqr import hole_ticks

pytestmark = pytest.mark.ros

from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

UR5 = CONFIG / 'ur5.yaml'


def capture(domain: int, tmp_path: Path, config: Path, steps: int, *extra: str,
            timeout: float = 120.0) -> tuple[list[JointState], list[Float64MultiArray], str]:
    """Run the planner to ``demo.max_steps = steps``; every joint_states and true_weights."""
    ros = RosNode('planner_capture', domain, tmp_path)
    states: list[JointState] = []
    truth: list[Float64MultiArray] = []
    ros.node.create_subscription(JointState, '/joint_states', states.append, deep_qos())
    ros.node.create_subscription(Float64MultiArray, '/true_weights', truth.append,
                                 latched_qos())
    proc = spawn(node_cmd('nodes.robot_planner', config, '-p', f'demo.max_steps:={steps}',
                          '-p', 'demo.wait_for_subscribers:=1', *extra), domain, tmp_path)
    try:
        assert ros.spin_until(lambda: proc.poll() is not None, timeout), 'planner hung'
        ros.spin_until(lambda: len(states) >= steps and truth, 5)
    finally:
        ros.close()
        rc, out, err = finish(proc, signal.SIGINT)
    assert rc == 0, err
    assert 'Traceback' not in out + err
    return states, truth, err


def split_episodes(msgs: list[JointState], joints: list[str], period_ns: int
                   ) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[int]]:
    """Messages → episodes of (xs, us) in the URDF's joint order, split at stamp holes."""
    stamps = np.array([stamp_of(m.header) for m in msgs])
    gaps = np.diff(stamps)
    episodes, start = [], 0
    for end in [*(np.flatnonzero(gaps != period_ns) + 1).tolist(), len(msgs)]:
        xs, us = [], []
        for msg in msgs[start:end]:
            where = {name: i for i, name in enumerate(msg.name)}
            idx = [where[j] for j in joints]
            xs.append(np.concatenate((np.array(msg.position)[idx], np.array(msg.velocity)[idx])))
            us.append(np.array(msg.effort)[idx])
        episodes.append((np.array(xs), np.array(us)))
        start = end
    return episodes, gaps.tolist()


def test_publishes_the_planned_optimum_with_shuffled_names_and_stamp_holes(tmp_path):
    problem = load_problem(UR5)
    model, demo = problem.model, problem.demo()
    assert isinstance(model, URDFModel)
    length, steps = 30, 75  # two whole episodes and half of a third
    msgs, truth, err = capture(205, tmp_path, UR5, steps, '-p', f'demo.episode_steps:={length}',
                               '-p', 'demo.extra_joints:=[gripper_finger, conveyor]')
    assert len(msgs) == steps
    # the truth, latched, labelled as the estimator's weights
    assert truth and np.array_equal(truth[-1].data, demo.q_true)
    assert [d.label for d in truth[-1].layout.dim[1:]] == model.labels
    # every joint (and the extra ones) exactly once, with position, velocity and effort
    expected = sorted([*model.joints, 'gripper_finger', 'conveyor'])
    orders = set()
    for msg in msgs:
        assert sorted(msg.name) == expected
        assert len(msg.position) == len(msg.velocity) == len(msg.effort) == len(expected)
        orders.add(tuple(msg.name))
    assert len(orders) >= steps - 2  # 8! orders: a new order for (nearly) every message
    # stamps: dt within an episode, a hole of hole_ticks (or more) sample times between
    period = round(model.dt * 1e9)
    episodes, gaps = split_episodes(msgs, model.joints, period)
    assert [xs.shape[0] for xs, _ in episodes] == [30, 30, 15]
    holes = [g for g in gaps if g != period]
    assert len(holes) == 2
    assert all(g % period == 0 and g // period >= 1 + hole_ticks(1.5) for g in holes), holes
    # the data are the FDDP optimum from each episode's start, the first from demo.x0,
    # the others random starts of the same norm
    np.testing.assert_array_equal(episodes[0][0][0], demo.x0)
    for xs, us in episodes:
        x0 = xs[0]
        assert np.isclose(np.linalg.norm(x0), np.linalg.norm(demo.x0), rtol=1e-12)
        plan = plan_episode(model, demo.q_true, x0, length)
        k = xs.shape[0]
        np.testing.assert_allclose(xs, plan.xs[:k], rtol=0, atol=1e-12)
        np.testing.assert_allclose(us, plan.us[:k], rtol=0, atol=1e-12)
        for i in range(k - 1):  # the arm's own dynamics link consecutive samples
            np.testing.assert_allclose(model.f(xs[i], us[i]), xs[i + 1], rtol=0, atol=1e-12)
    # ... and they identify the weights, end-effector term included
    est = problem.estimator()
    errors = []
    for xs, us in episodes:
        est.break_sequence()
        errors += [np.linalg.norm(r.weights - demo.q_true) / np.linalg.norm(demo.q_true)
                   for r in batch(est, xs, us) if r.identified]
    # measured: 19 identifications, errors ≤ 7.4e-9
    assert isinstance(est, SIOC) and len(errors) >= 10 and max(errors) < 1e-6, errors
    assert 'published 75 pairs (3 episodes, 0 skipped)' in err and 'FDDP per episode' in err


def test_noise_relative_urdf_and_rate(tmp_path):
    """Measurement noise of the noise section; a URDF relative to the params file."""
    robot = tmp_path / 'robot'
    robot.mkdir()
    shutil.copy(example_urdf('ur5'), robot / 'arm.urdf')
    text = UR5.read_text().replace('urdf: example-robot-data:ur5', 'urdf: robot/arm.urdf')
    text = text.replace('    demo:\n', '    noise: {state_std: 0.001, control_std: 0.01}\n'
                                      '    demo:\n')
    config = tmp_path / 'noisy.yaml'
    config.write_text(text)  # the node runs in the repository: the path is the file's
    problem = load_problem(config)
    model, demo = problem.model, problem.demo()
    assert isinstance(model, URDFModel) and model.urdf == robot / 'arm.urdf'
    length = 100
    msgs, _, err = capture(206, tmp_path, config, 2 * length, '-p', 'demo.rate:=200.0')
    assert 'at 200 Hz' in err
    episodes, _ = split_episodes(msgs, model.joints, round(model.dt * 1e9))
    assert [xs.shape[0] for xs, _ in episodes] == [length, length]
    # episode 0 starts at demo.x0 (episode 1's start is noisy: not re-plannable exactly)
    plan = plan_episode(model, demo.q_true, demo.x0, length)
    dx, du = episodes[0][0] - plan.xs, episodes[0][1] - plan.us
    # 1200 and 600 draws: the sample std is within 10 % of the true one (≈ 5 sigma)
    assert abs(dx.std() / 1e-3 - 1.0) < 0.1 and abs(du.std() / 1e-2 - 1.0) < 0.1, (
        dx.std(), du.std())
    assert abs(dx.mean()) < 2e-4 and abs(du.mean()) < 2e-3


@pytest.mark.parametrize(('args', 'key'), [
    (['--params-file', str(CONFIG / 'demo.yaml')], 'system.urdf'),
    (['--params-file', str(UR5), '-p', 'demo.extra_joints:=[elbow_joint]'],
     'demo.extra_joints'),
])
def test_bad_configuration_exits_2_naming_the_key(tmp_path, args, key):
    proc = spawn(['-m', 'sioc_ros.nodes.robot_planner', '--ros-args', *args], 207, tmp_path)
    rc, out, err = finish(proc, timeout=60, fail_on_hang=True)
    assert rc == 2, err
    assert f'bad parameter {key}:' in err and 'Traceback' not in out + err


def test_the_demo_monitor_reads_the_planners_joint_states(tmp_path):
    """The live demo's listener orders joint_states by the URDF's joints (domain 204)."""
    import os

    from sioc_ros.cli.rosenv import ros_env
    from sioc_ros.nodes.monitor import DemoMonitor

    problem = load_problem(UR5)
    model, demo = problem.model, problem.demo()
    os.environ.update({k: v for k, v in ros_env(204, str(tmp_path / 'log')).items()
                       if k.startswith('ROS_')})
    monitor = DemoMonitor(model.n_f, 'joint_states', '/robot', joints=model.joints)
    proc = spawn(node_cmd('nodes.robot_planner', UR5, '-r', '__ns:=/robot',
                          '-p', 'demo.max_steps:=20', '-p', 'demo.wait_for_subscribers:=1',
                          '-p', 'demo.extra_joints:=[gripper]'), 204, tmp_path)
    try:
        assert monitor.spin_until(lambda: proc.poll() is not None, 60)
        monitor.spin_until(lambda: len(monitor.xs) >= 20 and monitor.truth is not None, 5)
    finally:
        monitor.close()
        rc, _, err = finish(proc, signal.SIGINT)
    assert rc == 0, err
    plan = plan_episode(model, demo.q_true, demo.x0, int(problem.params['demo.episode_steps']))
    np.testing.assert_allclose(np.array(monitor.xs), plan.xs[:20], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.array(monitor.us), plan.us[:20], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(monitor.truth, demo.q_true)


# ---------------------------------------------------------------------------- the estimator side
def test_joint_states_input_defaults_to_the_urdf_joints():
    """input.state_joints / control_joints default to the URDF's joints in joint_states mode."""
    from sioc_core.errors import ConfigError
    from sioc_ros.pipeline.live import InputSettings, LiveEstimator
    from sioc_ros.pipeline.params import load_problem as load_node_problem

    problem = load_node_problem(UR5)
    model = problem.model
    live = LiveEstimator(problem)
    assert live.settings.state_joints == live.settings.control_joints == tuple(model.joints)
    # a message in any order with an extra joint gives x = [q; v], u = tau in URDF order
    x = np.arange(12.0)
    u = np.arange(6.0) + 100.0
    order = [3, 0, 5, 1, 4, 2]
    msg = JointState()
    msg.name = ['gripper', *[model.joints[i] for i in order]]
    msg.position = [9.0, *[x[i] for i in order]]
    msg.velocity = [9.0, *[x[6 + i] for i in order]]
    msg.effort = [9.0, *[u[i] for i in order]]
    got_x, got_u = live.reader.state(msg), live.reader.control(msg)
    np.testing.assert_array_equal(got_x, x)
    np.testing.assert_array_equal(got_u, u)
    # given lists win; stamped mode keeps reading by position; a linear model needs them
    given = InputSettings.from_params({**problem.params, 'input.state_joints': ['a', 'b']},
                                      model)
    assert given.state_joints == ('a', 'b') and given.control_joints == tuple(model.joints)
    stamped = InputSettings.from_params({**problem.params, 'input.mode': 'stamped'}, model)
    assert stamped.state_joints is None and stamped.control_joints is None
    with pytest.raises(ConfigError, match='unless system.urdf names the joints') as info:
        InputSettings.from_params({'input.mode': 'joint_states'})
    assert info.value.key == 'input.state_joints'
    with pytest.raises(ConfigError, match=r'must be true for a URDF model') as info:
        LiveEstimator(load_node_problem(UR5), InputSettings.from_params(
            {**problem.params, 'input.velocity': False}, model))
    assert info.value.key == 'input.velocity'


def test_the_robot_demo_recovers_the_ur5_weights_live(tmp_path):
    """``bash scripts/demo.sh --robot ur5``'s launcher: planner → estimator over DDS."""
    import re
    import subprocess
    import sys

    from sioc_ros.cli.rosenv import ros_env

    proc = subprocess.run([sys.executable, '-m', 'sioc_ros.cli.demo', '--robot', 'ur5',
                           '--domain-id', '201', '--figures', str(tmp_path / 'fig')],
                          env=ros_env(201, str(tmp_path / 'log')), cwd=tmp_path,
                          capture_output=True, text=True, timeout=240, check=False)
    out = proc.stdout
    assert proc.returncode == 0, out[-3000:] + proc.stderr[-3000:]
    assert 'pairs processed: 300 of 300' in out
    assert 'exit codes: robot_planner 0, estimator 0' in out
    ids = int(re.search(r'identifications: (\d+)', out).group(1))
    final, worst = map(float, re.search(r'relative error: final (\S+), max (\S+) ',
                                        out).groups())
    # measured: 64 identifications in 300 pairs, final 7.9e-10, max 1.8e-8
    assert ids >= 20 and final <= 1e-6 and worst <= 1e-6, (ids, final, worst)
    assert (tmp_path / 'fig' / 'demo_ur5.png').stat().st_size > 10_000
