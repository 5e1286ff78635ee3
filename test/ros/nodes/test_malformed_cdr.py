"""Malformed CDR buffers over real DDS: counted, dropped, the node alive (domains 231-232).

Jazzy's ``Publisher.publish(bytes)`` publishes serialized bytes unchanged, so any
participant can send buffers that are no JointState / Float64MultiArray at all. The
estimator must count each under ``rejected.malformed`` and go on estimating.
"""

from __future__ import annotations

import signal
import struct

import numpy as np
import pytest
from helpers_nodes import (
    CONFIG,
    RosNode,
    deep_qos,
    diag_values,
    finish,
    joint_states,
    node_cmd,
    spawn,
    wait_heard,
)

from sioc_core.problem import load_problem
from sioc_core.simulate import dlqr_gain, simulate_lqr

pytestmark = pytest.mark.ros

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray, UInt32  # noqa: E402

SIM1 = CONFIG / 'sim1.yaml'
T0 = 1_750_000_000 * 10**9
PERIOD = 20_000_000

#: Buffers no decoder accepts: a truncated header, a string length past the end (the fast
#: JointState parser gives up, rclpy's deserialiser refuses), a sequence count of 2^32-1,
#: a big-endian header followed by junk, and a single byte.
BAD = [b'\x00\x01\x00\x00\x01\x02',
       b'\x00\x01\x00\x00' + struct.pack('<iI', 1, 2) + struct.pack('<I', 0xFFFFFFF0) + b'ab',
       b'\x00\x01\x00\x00' + struct.pack('<iII', 1, 2, 1) + b'\x00\x00\x00\x00'
       + struct.pack('<I', 0xFFFFFFFF) + b'\x00' * 8,
       b'\x00\x00\x00\x00' + bytes(range(200, 255)),
       b'\xff']


def _decodes(data, msg_type):
    from rclpy.serialization import deserialize_message

    try:
        deserialize_message(data, msg_type)
    except Exception:  # noqa: BLE001 - what the node's rclpy fallback meets
        return False
    return True


def _trajectory(steps):
    problem = load_problem(SIM1)
    model = problem.linear
    return simulate_lqr(model, dlqr_gain(model, problem.demo().q_true),
                        np.array([1.0, 1.0, 1.0]), steps)


def _run(mode, domain, tmp_path):
    """Bad buffers on state and control between good pairs; returns what was heard."""
    xs, us = _trajectory(40)
    msg_type = JointState if mode == 'stamped' else Float64MultiArray
    # array mode: the stamps are publish times, irregular in this lock-step loop; a long
    # given period keeps every pair in sequence, as the stamped mode's exact grid does
    period = PERIOD / 1e9 if mode == 'stamped' else 10.0
    est = spawn(node_cmd('nodes.estimator', SIM1, '-p', 'diagnostics.period:=0.2',
                         '-p', f'input.mode:={mode}', '-p', 'input.reliability:=reliable',
                         '-p', f'input.period:={period}'), domain, tmp_path)
    ros = RosNode(f'malformed_{mode}', domain, tmp_path)
    dims, diags = [], []
    ros.node.create_subscription(UInt32, '/sioc_estimator/intersection_dim',
                                 lambda m: dims.append(m.data), deep_qos())
    ros.node.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 100)
    pubs = {t: ros.node.create_publisher(msg_type, f'/{t}', deep_qos(100))
            for t in ('state', 'control')}
    sent_bad = 0

    def good(k):
        if mode == 'stamped':
            stamp = T0 + k * PERIOD
            return joint_states(stamp, x=xs[k]), joint_states(stamp, u=us[k])
        return (Float64MultiArray(data=[float(v) for v in xs[k]]),
                Float64MultiArray(data=[float(v) for v in us[k]]))

    try:
        assert ros.spin_until(lambda: all(ros.node.count_subscribers(f'/{t}') >= 1
                                          for t in pubs), 20)
        assert wait_heard(ros, diags)
        for k in range(40):
            if k % 4 == 1:  # malformed buffers on both topics before this pair
                for data in BAD:
                    pubs['state' if sent_bad % 2 == 0 else 'control'].publish(data)
                    sent_bad += 1
                ros.spin_for(0.05)
            want = len(dims) + 1
            state, control = good(k)
            pubs['state'].publish(state)
            pubs['control'].publish(control)
            assert ros.spin_until(lambda want=want: len(dims) >= want, 10), f'pair {k}'
        count = len(diags)
        assert ros.spin_until(lambda: len(diags) >= count + 2, 10)
        inputs = diag_values(diags[-1], ': input')[0]
        alive = est.poll() is None
    finally:
        ros.close()
        rc, _, err = finish(est, signal.SIGINT)
    return dims, inputs, sent_bad, alive, rc, err


@pytest.mark.parametrize(('mode', 'domain'), [('stamped', 231), ('array', 232)])
def test_malformed_buffers_are_counted_and_the_node_goes_on(mode, domain, tmp_path):
    dims, inputs, sent_bad, alive, rc, err = _run(mode, domain, tmp_path)
    assert alive and rc == 0, err
    assert 'Traceback' not in err, err
    assert sent_bad == 10 * len(BAD)
    # every good pair was estimated, and estimation went on to an identification
    assert len(dims) == 40 and int(inputs['pairs_processed']) == 40
    assert min(dims) == 1
    # a buffer rclpy cannot deserialise is 'malformed'; one that happens to be a valid
    # message (of the wrong length) is counted under that reason instead
    msg_type = JointState if mode == 'stamped' else Float64MultiArray
    undecodable = sum(not _decodes(data, msg_type) for data in BAD)
    assert undecodable >= 4
    assert inputs['rejected.malformed'] == str(10 * undecodable), inputs
    assert inputs['rejected_total'] == str(sent_bad)
    assert 'malformed' in err  # the log line names the reason
