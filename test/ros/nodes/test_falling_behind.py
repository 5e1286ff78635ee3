"""Over DDS: the estimator node says in its diagnostics when it falls behind its input.

A UR5 with a noise section (the ``noisy`` estimator, several ms per pair on this machine)
is fed ``joint_states`` at 500 Hz, stamped with the publisher's clock: faster than it can
estimate. Its ``input`` status must WARN 'falling behind the input' with a lag and a
backlog that match what was published. Domain 200.
"""

from __future__ import annotations

import signal
import time

import numpy as np
import pytest
from helpers_nodes import CONFIG, Capture, RosNode, diag_values, finish, node_cmd, spawn

DOMAIN = 200
RATE = 500.0  # Hz
SECONDS = 1.5


def _episode():
    from sioc_core.problem import load_problem
    from sioc_core.robots import plan_episode

    problem = load_problem(CONFIG / 'ur5.yaml')
    demo = problem.demo()
    xs, us = plan_episode(problem.model, demo.q_true, demo.x0, 30)[:2]
    return problem.model, np.asarray(xs), np.asarray(us)


@pytest.mark.ros
def test_node_reports_lag_and_backlog_when_the_input_is_faster(tmp_path):
    from sensor_msgs.msg import JointState

    model, xs, us = _episode()
    config = tmp_path / 'ur5_noisy.yaml'
    config.write_text((CONFIG / 'ur5.yaml').read_text(encoding='utf-8').rstrip('\n')
                      + '\n    noise: {state_std: 1.0e-4, control_std: 1.0e-3}\n',
                      encoding='utf-8')
    est = spawn(node_cmd('nodes.estimator', config, '-p', 'diagnostics.period:=0.5',
                         '-p', f'input.period:={1.0 / RATE}'), DOMAIN, tmp_path)
    ros = RosNode('realtime_check', DOMAIN, tmp_path)
    cap = Capture(ros)
    pub = ros.node.create_publisher(JointState, '/joint_states', 100)
    rng = np.random.default_rng(0)
    nv, sent = model.nv, 0
    try:
        assert ros.spin_until(lambda: pub.get_subscription_count() >= 1, 30)
        assert cap.wait_estimator(ros)
        start = time.monotonic()
        clock = ros.node.get_clock()
        while time.monotonic() - start < SECONDS:
            k = sent % xs.shape[0]
            msg = JointState()
            msg.header.stamp = clock.now().to_msg()
            msg.name = list(model.joints)
            x = xs[k] + rng.normal(0.0, 1e-4, model.n)
            msg.position = [float(v) for v in x[:nv]]
            msg.velocity = [float(v) for v in x[nv:]]
            msg.effort = [float(v) for v in us[k] + rng.normal(0.0, 1e-3, model.m)]
            pub.publish(msg)
            sent += 1
            ros.executor.spin_once(timeout_sec=0.0)
            time.sleep(max(0.0, start + sent / RATE - time.monotonic()))
        elapsed = time.monotonic() - start

        def behind():
            for array in cap.diags:
                values, status = diag_values(array, ': input')
                if status is not None and 'falling behind the input' in status.message:
                    return values, status
            return None

        assert ros.spin_until(lambda: behind() is not None, 20), [
            diag_values(a, ': input')[1].message for a in cap.diags]
        values, status = behind()
    finally:
        ros.close()
        rc, _, err = finish(est, signal.SIGINT)
    assert rc == 0, err
    assert status.level == b'\x01'  # WARN
    lag, backlog = float(values['lag']), float(values['backlog_pairs'])
    processed = int(values['pairs_processed'])
    # behind by 3 periods or more, and by no more than the whole run (clocks agree here)
    assert backlog >= 3.0 and 3.0 / RATE <= lag <= elapsed + 20.0
    assert float(values['lag_max']) >= lag
    assert 0 < processed < sent
