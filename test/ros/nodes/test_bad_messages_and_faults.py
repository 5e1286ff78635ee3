"""Hardening over real DDS: bad messages, a killed publisher, loss, reset under load.

The estimator node runs in its own process; this process publishes (or runs the demo
publisher) and listens. Domains 170-173; the network rule of ``scripts/test.sh``.
"""

from __future__ import annotations

import itertools
import signal
import time

import numpy as np
import pytest
from helpers_nodes import (
    CONFIG,
    RosNode,
    deep_qos,
    diag_values,
    finish,
    joint_states,
    latched_qos,
    node_cmd,
    rel_err,
    spawn,
    stamp_of,
    stop_all,
    wait_heard,
)

from sioc_core.problem import load_problem
from sioc_core.simulate import dlqr_gain, simulate_lqr

pytestmark = pytest.mark.ros

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray, UInt32  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

SIM1 = CONFIG / 'sim1.yaml'
T0 = 1_750_000_000 * 10**9
PERIOD = 20_000_000  # 50 Hz sample times in the stamps
WEIGHTS_TOL = 1e-6


@pytest.fixture(scope='module')
def sim1():
    return load_problem(SIM1)


class Listener:
    """What the estimator publishes: dims, weights, diagnostics (and optionally inputs)."""

    def __init__(self, ros, inputs=False):
        node = ros.node
        self.dims, self.weights, self.diags = [], [], []
        self.states, self.controls = [], []
        node.create_subscription(UInt32, '/sioc_estimator/intersection_dim',
                                 lambda m: self.dims.append(m.data), deep_qos())
        node.create_subscription(Float64MultiArray, '/sioc_estimator/weights',
                                 self.weights.append, latched_qos())
        node.create_subscription(DiagnosticArray, '/diagnostics', self.diags.append, 100)
        if inputs:
            node.create_subscription(JointState, '/state', lambda m: self.states.append(
                (stamp_of(m.header), list(m.position))), deep_qos())
            node.create_subscription(JointState, '/control', lambda m: self.controls.append(
                (stamp_of(m.header), list(m.effort))), deep_qos())

    def diag(self, suffix):
        return diag_values(self.diags[-1], suffix)[0] if self.diags else None

    def fresh_diag(self, ros, suffix, timeout=10.0):
        """Key/values of a diagnostics message received after this call."""
        count = len(self.diags)
        assert ros.spin_until(lambda: len(self.diags) >= count + 2, timeout), 'no diagnostics'
        return self.diag(suffix)


def core(problem, xs, us, steps):
    """What the node must publish for these pairs: dims (None → N) and weights."""
    estimator = problem.estimator()
    records = estimator.batch(xs, us, steps)
    size = problem.model.n + problem.model.n_f
    return ([size if r.dim is None else r.dim for r in records],
            [r.weights for r in records if r.identified], (records, estimator))


def wait_connected(ros, topics):
    return ros.spin_until(lambda: all(ros.node.count_subscribers(t) >= 1 for t in topics)
                          and ros.node.count_publishers('/sioc_estimator/intersection_dim')
                          >= 1, 20)


def trajectory(problem, x0, steps):
    model = problem.linear
    return simulate_lqr(model, dlqr_gain(model, problem.demo().q_true), np.asarray(x0), steps)


# ------------------------------------------------------------------ bad messages
def _bad(kind, stamp, n, m):
    """(topic, JointState) of one bad message of ``kind`` at ``stamp``."""
    if kind == 'wrong_length_state':
        return 'state', joint_states(stamp, x=np.ones(n + 1))
    if kind == 'wrong_length_control':
        return 'control', joint_states(stamp, u=np.ones(m - 1))
    if kind == 'nan_state':
        return 'state', joint_states(stamp, x=[np.nan] + [1.0] * (n - 1))
    if kind == 'inf_control':
        return 'control', joint_states(stamp, u=[np.inf] + [0.0] * (m - 1))
    if kind == 'empty_state':
        return 'state', joint_states(stamp, x=[])
    if kind == 'empty_control':
        return 'control', joint_states(stamp, u=[])
    if kind == 'absurd_state':
        return 'state', joint_states(stamp, x=[1e300] + [1.0] * (n - 1))
    if kind == 'absurd_control':
        return 'control', joint_states(stamp, u=[-1e200] * m)
    if kind == 'names_state':
        msg = joint_states(stamp, x=np.ones(n))
        msg.name = [f'j{i}' for i in range(n - 1)]
        return 'state', msg
    if kind == 'names_control':
        msg = joint_states(stamp, u=np.ones(m))
        msg.name = [f'j{i}' for i in range(m + 2)]
        return 'control', msg
    msg = f'unknown kind {kind}'
    raise ValueError(msg)


#: conversion failures, sent with the stamp of the *next* good pair (the hardest case)
CONVERSION = {'wrong_length_state': 'wrong_length', 'wrong_length_control': 'wrong_length',
              'nan_state': 'non_finite', 'inf_control': 'non_finite',
              'empty_state': 'empty', 'empty_control': 'empty',
              'absurd_state': 'absurd_magnitude', 'absurd_control': 'absurd_magnitude',
              'names_state': 'name_length_mismatch', 'names_control': 'name_length_mismatch'}


def test_every_bad_message_is_counted_and_changes_nothing(sim1, tmp_path):
    """Each kind mid-stream of a good sim 1 stream: dims exactly the clean run's."""
    domain = 170
    n, m = sim1.model.n, sim1.model.m
    xs, us = trajectory(sim1, [1.0, 1.0, 1.0], 50)
    # lock step: the period given, so each pair is decided at once (a learned period holds
    # a stream's first pairs until it is confirmed)
    est = spawn(node_cmd('nodes.estimator', SIM1, '-p', 'diagnostics.period:=0.2',
                         '-p', f'input.period:={PERIOD / 1e9}'), domain, tmp_path)
    ros = RosNode('bad_messages', domain, tmp_path)
    lis = Listener(ros)
    pubs = {'state': ros.node.create_publisher(JointState, '/state', deep_qos(100)),
            'control': ros.node.create_publisher(JointState, '/control', deep_qos(100))}
    kinds = list(CONVERSION)
    expected = dict.fromkeys(set(CONVERSION.values()), 0)
    expected.update(duplicate_stamp=0, stamp_backwards=0, unpaired_state=0,
                    unpaired_control=0)
    try:
        assert wait_connected(ros, ['/state', '/control'])
        assert wait_heard(ros, lis.diags)  # the estimator's outputs reach us
        for k in range(50):
            stamp = T0 + k * PERIOD
            if 3 <= k < 3 + len(kinds):  # one conversion failure before pairs 3..12
                topic, msg = _bad(kinds[k - 3], stamp, n, m)
                pubs[topic].publish(msg)
                expected[CONVERSION[kinds[k - 3]]] += 1
            want = len(lis.dims) + 1
            pubs['state'].publish(joint_states(stamp, x=xs[k]))
            pubs['control'].publish(joint_states(stamp, u=us[k]))
            assert ros.spin_until(lambda want=want: len(lis.dims) >= want, 10), f'pair {k}'
            if k == 15:  # the pair again: both duplicates
                pubs['state'].publish(joint_states(stamp, x=xs[k]))
                pubs['control'].publish(joint_states(stamp, u=us[k]))
                expected['duplicate_stamp'] += 2
            elif k == 18:  # stamps going backwards, with plausible values
                pubs['state'].publish(joint_states(stamp - 5 * PERIOD, x=xs[k - 5]))
                pubs['control'].publish(joint_states(stamp - 3 * PERIOD, u=us[k - 3]))
                expected['stamp_backwards'] += 2
            elif k == 21:  # a state without its control, off the sample grid
                pubs['state'].publish(joint_states(stamp + PERIOD // 2, x=xs[k]))
                expected['unpaired_state'] += 1
            elif k == 24:  # a control without its state
                pubs['control'].publish(joint_states(stamp + PERIOD // 3, u=us[k]))
                expected['unpaired_control'] += 1
            elif k == 27:  # a waiting state sent twice before its control
                pubs['state'].publish(joint_states(stamp + PERIOD, x=xs[k + 1]))
                pubs['state'].publish(joint_states(stamp + PERIOD, x=xs[k + 1]))
                expected['duplicate_stamp'] += 2  # this copy and the loop's next one
            if k in (15, 18, 21, 24):
                ros.spin_for(0.05)
        inputs = lis.fresh_diag(ros, ': input')
        estimate = lis.diag(': estimate')
        alive = est.poll() is None
    finally:
        ros.close()
        rc, _, err = finish(est, signal.SIGINT)
    assert alive and rc == 0, err
    assert 'Traceback' not in err
    dims, identified, (records, core_estimator) = core(sim1, xs, us, range(50))
    assert lis.dims == dims  # the state never changed: exactly the clean stream's dims
    assert len(lis.weights) == len(identified) >= 8
    q = sim1.demo().q_true
    assert max(rel_err(w.data, q) for w in lis.weights) <= WEIGHTS_TOL
    for got, want in zip(lis.weights, identified, strict=True):
        np.testing.assert_allclose(got.data, want, rtol=1e-12, atol=0.0)
    for reason, count in expected.items():
        assert inputs[f'rejected.{reason}'] == str(count), (reason, inputs)
    assert inputs['rejected_total'] == str(sum(expected.values()))
    assert inputs['pairs_processed'] == '50' and inputs['missing_steps'] == '0'
    assert estimate['estimator_errors'] == '0'
    # the certificate of the latest identification, as the core gave it
    last = [r for r in records if r.identified][-1]
    assert estimate['last_certified'] == ('true' if last.certified else 'false')
    assert float(estimate['last_identified_stats.sigma_ratio']) == pytest.approx(
        last.stats['sigma_ratio'], rel=1e-5)
    assert float(estimate['last_identified_stats.rel_residual']) == pytest.approx(
        last.stats['rel_residual'], rel=1e-5)
    assert float(estimate['last_error_bound']) == pytest.approx(last.error_bound, rel=1e-5)
    assert estimate['certified'] == str(sum(r.certified for r in records))
    verdict = core_estimator.certificate.reason
    assert estimate['last_certificate'].split(':')[0] == verdict.split(':')[0]


# ------------------------------------------------------------------ faults
def test_demo_publisher_killed_and_restarted(sim1, tmp_path):
    """SIGKILL the demo mid-run, restart it: a new cycle at the stamp gap, right weights."""
    domain = 171
    ros = RosNode('kill_restart', domain, tmp_path)
    lis = Listener(ros, inputs=True)
    est = spawn(node_cmd('nodes.estimator', SIM1, '-p', 'diagnostics.period:=0.25'), domain,
                tmp_path)
    demo_args = ('-p', 'demo.rate:=100.0', '-p', 'demo.episode_steps:=40',
                 '-p', 'demo.wait_for_subscribers:=2')
    demo = spawn(node_cmd('nodes.demo_lqr', SIM1, *demo_args), domain, tmp_path)
    second = None
    try:
        assert ros.spin_until(lambda: len(lis.weights) >= 4, 30), 'no estimates'
        demo.kill()  # SIGKILL: no clean shutdown, messages may be cut
        demo.wait(10)
        ros.spin_for(0.5)
        n_first = len(lis.states)
        dims_first = len(lis.dims)
        second = spawn(node_cmd('nodes.demo_lqr', SIM1, *demo_args), domain, tmp_path)
        assert ros.spin_until(lambda: len(lis.dims) >= dims_first + 60, 30), 'not resumed'
        second.send_signal(signal.SIGINT)
        finish(second)
        ros.spin_for(0.3)
        inputs = lis.fresh_diag(ros, ': input')
        alive = est.poll() is None
    finally:
        ros.close()
        rc, _, err = finish(est, signal.SIGINT)
        stop_all(demo, second)
    assert alive and rc == 0, err
    assert 'Traceback' not in err
    q = sim1.demo().q_true
    assert max(rel_err(w.data, q) for w in lis.weights) <= WEIGHTS_TOL
    assert int(inputs['missing_steps']) >= 1
    # after the restart the node started afresh (N) and identified again, as the core does
    pairs_second = _pairs(lis.states[n_first:], lis.controls)
    xs2 = np.array([x for _, x, _ in pairs_second])
    us2 = np.array([u for _, _, u in pairs_second])
    labels = _labels([s for s, _, _ in pairs_second], 1.5 * 10_000_000)
    dims2, ids2, _ = core(sim1, xs2, us2, labels)
    assert lis.dims[-len(dims2):] == dims2
    assert dims2[0] == sim1.model.n + sim1.model.n_f
    assert len(ids2) >= 3


def _pairs(states, controls):
    """(stamp, x, u) for the states that have a control with the same stamp."""
    by_stamp = {s: u for s, u in controls}
    return [(s, x, by_stamp[s]) for s, x in states if s in by_stamp]


def _labels(stamps, gap_ns):
    labels = [0]
    for a, b in itertools.pairwise(stamps):
        labels.append(labels[-1] + (2 if b - a > gap_ns else 1))
    return labels


def test_ten_percent_message_loss_still_identifies(sim1, tmp_path):
    """Each state and control dropped with probability 0.1: identifications keep coming,
    every one right, each lost pair a missing step (``input.period`` given)."""
    domain = 172
    rng = np.random.default_rng(6)
    episodes = [trajectory(sim1, rng.normal(size=3), 40) for _ in range(5)]
    est = spawn(node_cmd('nodes.estimator', SIM1, '-p', 'input.period:=0.02',
                         '-p', 'diagnostics.period:=0.2'), domain, tmp_path)
    ros = RosNode('loss', domain, tmp_path)
    lis = Listener(ros)
    pub_x = ros.node.create_publisher(JointState, '/state', deep_qos(1000))
    pub_u = ros.node.create_publisher(JointState, '/control', deep_qos(1000))
    sent_pairs, lost_x, lost_u, step = [], 0, 0, 0
    try:
        assert wait_connected(ros, ['/state', '/control'])
        assert wait_heard(ros, lis.diags)  # the estimator's outputs reach us
        for xs, us in episodes:
            for x, u in zip(xs, us, strict=True):
                stamp = T0 + step * PERIOD
                keep_x, keep_u = rng.random() >= 0.1, rng.random() >= 0.1
                if keep_x:
                    pub_x.publish(joint_states(stamp, x=x))
                if keep_u:
                    pub_u.publish(joint_states(stamp, u=u))
                lost_x += not keep_x
                lost_u += not keep_u
                if keep_x and keep_u:
                    sent_pairs.append((step, x, u))
                step += 1
                ros.spin_for(0.004)
            step += 3  # a hole between episodes, as the demo leaves
        assert ros.spin_until(lambda: len(lis.dims) >= len(sent_pairs), 20)
        inputs = lis.fresh_diag(ros, ': input')
    finally:
        ros.close()
        rc, _, err = finish(est, signal.SIGINT)
    assert rc == 0, err
    assert lost_x > 10 and lost_u > 10
    steps = [k for k, _, _ in sent_pairs]
    xs = np.array([x for _, x, _ in sent_pairs])
    us = np.array([u for _, _, u in sent_pairs])
    dims, identified, _ = core(sim1, xs, us, steps)
    assert lis.dims == dims  # every lost pair was a break, as in the core with labels
    q = sim1.demo().q_true
    assert len(lis.weights) == len(identified) >= 10
    assert max(rel_err(w.data, q) for w in lis.weights) <= WEIGHTS_TOL
    assert inputs['pairs_processed'] == str(len(sent_pairs))
    assert int(inputs['missing_steps']) >= 10
    assert int(inputs['rejected.unpaired_state']) + int(inputs['rejected.unpaired_control']) \
        >= 10


def test_reset_under_load(sim1, tmp_path):
    """~/reset five times while the demo publishes at 400 Hz: each reset starts afresh."""
    domain = 173
    ros = RosNode('reset_load', domain, tmp_path)
    lis = Listener(ros)
    est = spawn(node_cmd('nodes.estimator', SIM1, '-p', 'diagnostics.period:=0.25'), domain,
                tmp_path)
    demo = spawn(node_cmd('nodes.demo_lqr', SIM1, '-p', 'demo.rate:=400.0',
                          '-p', 'demo.episode_steps:=40', '-p', 'demo.wait_for_subscribers:=1'),
                 domain, tmp_path)
    client = ros.node.create_client(Trigger, '/sioc_estimator/reset')
    responses = []
    try:
        assert client.wait_for_service(timeout_sec=20)
        assert ros.spin_until(lambda: len(lis.weights) >= 3, 30), 'no estimates'
        start, dims_at_start = time.monotonic(), len(lis.dims)
        for _ in range(5):
            future = client.call_async(Trigger.Request())
            assert ros.spin_until(future.done, 10), 'reset not answered under load'
            responses.append(future.result())
            ros.spin_for(0.3)
        rate = (len(lis.dims) - dims_at_start) / (time.monotonic() - start)
        weights_before_end = len(lis.weights)
        assert ros.spin_until(lambda: len(lis.weights) > weights_before_end, 10)
        estimate = lis.fresh_diag(ros, ': estimate')
        alive = est.poll() is None
    finally:
        ros.close()
        demo.send_signal(signal.SIGINT)
        finish(demo)
        rc, _, err = finish(est, signal.SIGINT)
    assert alive and rc == 0, err
    assert all(r.success and r.message.startswith('estimator reset after') for r in responses)
    assert estimate['resets'] == '5'
    assert rate > 100, f'only {rate:.0f} pairs/s reached the estimator: no load'
    # a reset never mixes data from before and after it: every estimate right
    q = sim1.demo().q_true
    assert max(rel_err(w.data, q) for w in lis.weights) <= WEIGHTS_TOL
    assert int(estimate['pairs_since_reset']) < int(estimate['pairs_processed'])
