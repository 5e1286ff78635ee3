"""``sioc bag record`` / ``sioc bag play`` over real DDS, and record → play → live estimator.

Every ROS process here follows the network rule: loopback-only discovery, a private
``ROS_DOMAIN_ID`` (140-149, one per test), its own ``ROS_LOG_DIR``; CI runs the suite
inside a private network namespace (scripts/test.sh).
"""

from __future__ import annotations

import itertools
import os
import signal
import time

import numpy as np
import pytest
from helpers_nodes import finish as nodes_finish
from helpers_nodes import spawn
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from sioc_core.paper import config_path
from sioc_core.problem import load_problem
from sioc_core.simulate import dlqr_gain, simulate_lqr
from sioc_ros.pipeline import bag

pytestmark = pytest.mark.ros

import rclpy  # noqa: E402 - a missing rclpy must fail, never skip
from rclpy.duration import Duration  # noqa: E402
from rclpy.qos import (  # noqa: E402
    DurabilityPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

TS = get_typestore(Stores.ROS2_JAZZY)
JS = 'sensor_msgs/msg/JointState'
SIM1 = config_path('sim1')
PERIOD_NS = 20_000_000  # the publisher's step period (50 Hz)
T0 = 1_790_000_000 * 10**9  # header stamp of step 0


# ----------------------------------------------------------------------------- helpers
@pytest.fixture(scope='module')
def problem():
    return load_problem(SIM1)


@pytest.fixture(scope='module')
def pairs(problem):
    demo = problem.demo()
    return simulate_lqr(problem.linear, dlqr_gain(problem.linear, demo.q_true),
                        np.array([0.8, -1.2, 1.5]), 50, problem.box, 0.0,
                        np.random.default_rng(0))


class RosNode:
    """An rclpy node in this process, in its own context and domain."""

    def __init__(self, name, domain_id, log_dir):
        # the network rule for this process too (the domain is passed to init below)
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        os.environ.setdefault('ROS_LOG_DIR', str(log_dir))
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, predicate, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return predicate()

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def finish(proc, sig=None, timeout=30):
    """:func:`helpers_nodes.finish`, failing the test when a process hangs."""
    return nodes_finish(proc, sig, timeout, fail_on_hang=True)


def sioc(*args):
    return ['-m', 'sioc_ros.cli', *args]


def joint_state(stamp, names, position=(), effort=()):
    from sensor_msgs.msg import JointState

    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 10**9)
    msg.name = list(names)
    msg.position = [float(v) for v in position]
    msg.effort = [float(v) for v in effort]
    return msg


# ----------------------------------------------------------------------------- record
@pytest.fixture(scope='module')
def recorded(tmp_path_factory, pairs):
    """A bag recorded by ``sioc bag record`` from a publisher of sim-1 pairs (domain 140)."""
    from sensor_msgs.msg import JointState

    tmp = tmp_path_factory.mktemp('record')
    out = tmp / 'rec'  # a rosbag2 directory, as ros2 bag record -o rec writes
    recorder = spawn(sioc('bag', 'record', str(out), '--topics', 'state', '/control'), 140, tmp)
    ros = RosNode('pairs_publisher', 140, tmp)
    try:
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        pub_x = ros.node.create_publisher(JointState, '/state', qos)
        pub_u = ros.node.create_publisher(JointState, '/control', qos)
        assert ros.spin_until(lambda: pub_x.get_subscription_count() >= 1
                              and pub_u.get_subscription_count() >= 1, 30), \
            'the recorder never subscribed'
        xs, us = pairs
        wall = [time.time_ns()]
        for k in range(len(xs)):
            stamp = T0 + k * PERIOD_NS
            pub_x.publish(joint_state(stamp, ['x1', 'x2', 'x3'], position=xs[k]))
            pub_u.publish(joint_state(stamp, ['u1', 'u2'], effort=us[k]))
            time.sleep(PERIOD_NS / 1e9)
        # every message acknowledged by the recorder: received and written
        assert pub_x.wait_for_all_acked(Duration(seconds=30))
        assert pub_u.wait_for_all_acked(Duration(seconds=30))
        wall.append(time.time_ns())
    finally:
        ros.close()
    rc, _, err = finish(recorder, signal.SIGINT)
    return out, rc, err, wall


def test_record_writes_what_was_published(recorded, pairs):
    out, rc, err, (wall0, wall1) = recorded
    assert rc == 0, err
    assert 'Traceback' not in err
    assert "subscribed to '/state' [sensor_msgs/msg/JointState] (reliable, volatile)" in err
    assert 'sioc bag record: 100 messages (/state 50, /control 50)' in err
    xs, us = pairs
    with Reader(out) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert set(conns) == {'/state', '/control'}
        for conn in conns.values():
            assert conn.msgtype == JS
            assert conn.ext.serialization_format == 'cdr'
            assert conn.digest == TS.hash_rihs01(JS)  # the publisher's type hash
            (qos,) = conn.ext.offered_qos_profiles  # what the publisher offered
            assert qos.reliability.name == 'RELIABLE'
            assert qos.durability.name == 'VOLATILE'
        got = {'/state': [], '/control': []}
        stamps = []
        for conn, t, raw in reader.messages():
            msg = TS.deserialize_cdr(raw, JS)  # the wire bytes, stored as they came
            got[conn.topic].append(msg)
            stamps.append(t)
    # receive timestamps: the wall clock while publishing, in order
    assert wall0 <= min(stamps) and max(stamps) <= wall1
    assert stamps == sorted(stamps)
    assert len(got['/state']) == len(got['/control']) == 50
    assert sorted(p.name for p in out.iterdir()) == ['metadata.yaml', 'rec.mcap']
    np.testing.assert_array_equal(np.array([m.position for m in got['/state']]), xs)
    np.testing.assert_array_equal(np.array([m.effort for m in got['/control']]), us)
    assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in got['/state']] == [
        T0 + k * PERIOD_NS for k in range(50)]


def test_recorded_bag_estimates_offline(recorded, problem, pairs):
    out = recorded[0]
    records = bag.estimate_bag(problem, problem.estimator(), out)
    expected = problem.estimator().batch(*pairs)
    assert [r.to_dict() for r in records] == [r.to_dict() for r in expected]
    q = problem.demo().q_true
    errs = [np.linalg.norm(r.weights - q) / np.linalg.norm(q) for r in records if r.identified]
    assert errs and max(errs) <= 1e-6


def test_record_stops_after_duration(tmp_path):
    out = tmp_path / 'empty'
    start = time.monotonic()
    proc = spawn(sioc('bag', 'record', str(out), '--topics', '/nobody', '--duration', '1.0',
                      '--storage', 'sqlite3'), 143, tmp_path)
    rc, _, err = finish(proc, timeout=60)
    assert rc == 0, err
    assert time.monotonic() - start < 30
    assert "topic '/nobody' had no publisher" in err and 'Traceback' not in err
    with Reader(out) as reader:  # a valid (empty) sqlite3 directory bag
        assert reader.message_count == 0
    assert (out / 'empty.db3').exists()


def test_record_refuses_existing_output(recorded, tmp_path):
    proc = spawn(sioc('bag', 'record', str(recorded[0]), '--topics', '/state'), 143, tmp_path)
    rc, out, err = finish(proc)
    assert rc == 2 and out == ''
    assert err.startswith('sioc: error: ') and 'exists already' in err
    assert 'Traceback' not in err


# ----------------------------------------------------------------------------- play
def test_record_play_live_estimator_matches_offline(recorded, problem, tmp_path):
    """The live node (use_sim_time) on ``sioc bag play --clock`` gives the offline result."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, UInt32

    out = recorded[0]
    offline = bag.estimate_bag(problem, problem.estimator(), out)
    size = problem.model.n + problem.model.n_f
    with Reader(out) as reader:
        bag_start, bag_end = reader.start_time, reader.end_time
    node = spawn(['-m', 'sioc_ros.nodes.estimator', '--ros-args', '--params-file', str(SIM1),
                  '-p', 'use_sim_time:=true'], 141, tmp_path)
    ros = RosNode('bag_live_check', 141, tmp_path)
    try:
        dims, weights, clocks, diags = [], [], [], []
        ros.node.create_subscription(UInt32, '/sioc_estimator/intersection_dim',
                                     lambda m: dims.append(m.data),
                                     QoSProfile(depth=1000,
                                                reliability=ReliabilityPolicy.RELIABLE))
        ros.node.create_subscription(
            Float64MultiArray, '/sioc_estimator/weights', lambda m: weights.append(list(m.data)),
            QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL))
        ros.node.create_subscription(Clock, '/clock', lambda m: clocks.append(
            m.clock.sec * 10**9 + m.clock.nanosec),
            QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))
        played = []
        for topic in ('/state', '/control'):  # so that each topic has 2 subscribers
            ros.node.create_subscription(JointState, topic, played.append,
                                         QoSProfile(depth=1000,
                                                    reliability=ReliabilityPolicy.RELIABLE))
        ros.node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: diags.append(
            m.header.stamp.sec * 10**9 + m.header.stamp.nanosec), QoSProfile(depth=100))
        # the node is up and subscribed to both inputs
        assert ros.spin_until(lambda: ros.node.count_subscribers('/state') >= 2
                              and ros.node.count_subscribers('/control') >= 2
                              and ros.node.count_publishers(
                                  '/sioc_estimator/intersection_dim') >= 1, 30), \
            'the estimator node did not come up'
        player = spawn(sioc('bag', 'play', str(out), '--clock', '--rate', '1.5',
                            '--wait-for-subscribers', '2'), 141, tmp_path)
        assert ros.spin_until(lambda: player.poll() is not None, 60)
        rc, _, err = finish(player)
        assert rc == 0, err
        assert 'published 100 messages' in err
        if not ros.spin_until(lambda: len(dims) >= len(offline) and len(played) >= 100,
                              10):
            node_out = finish(node, signal.SIGINT)
            pytest.fail(f'{len(dims)} of {len(offline)} dims, {len(played)} of 100 played: '
                        f'{dims}; node: {node_out}')
        # sim time: the node's next diagnostics carry the replayed clock (the bag's time)
        seen = len(diags)
        assert ros.spin_until(lambda: any(d >= bag_start for d in diags[seen:]), 10)
    finally:
        ros.close()
        rc_node, _, node_err = finish(node, signal.SIGINT)
    assert rc_node == 0, node_err
    # the same dimensions on every pair, and the same weights, as offline on the same bag
    assert dims == [size if r.dim is None else r.dim for r in offline]
    identified = [r.weights for r in offline if r.identified]
    assert weights, 'no estimate published'
    np.testing.assert_allclose(weights[-1], identified[-1], rtol=1e-12, atol=0.0)
    for got in weights:  # every published estimate is one of the offline ones
        assert any(np.allclose(got, w, rtol=1e-12, atol=0.0) for w in identified)
    q = problem.demo().q_true
    assert np.linalg.norm(np.array(weights[-1]) - q) / np.linalg.norm(q) <= 1e-6
    # /clock: bag time, from the start to the last message
    assert clocks and bag_start <= min(clocks) < max(clocks) <= bag_end
    assert len(played) == 100  # nothing lost: every topic was matched before playing
    assert all(d == 0 or bag_start <= d <= bag_end for d in diags)


def test_play_loop_until_sigterm(recorded, tmp_path):
    from sensor_msgs.msg import JointState

    ros = RosNode('loop_check', 142, tmp_path)
    try:
        states, sent = [], []

        def on_state(msg, info):
            states.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
            sent.append(info['source_timestamp'])  # the player's publish time

        ros.node.create_subscription(JointState, '/state', on_state,
                                     QoSProfile(depth=1000,
                                                reliability=ReliabilityPolicy.RELIABLE))
        player = spawn(sioc('bag', 'play', str(recorded[0]), '--loop', '--rate', '5',
                            '--topics', 'state', '--wait-for-subscribers', '1'), 142, tmp_path)
        assert ros.spin_until(lambda: len(states) > 60, 60), f'{len(states)} states received'
        rc, _, err = finish(player, signal.SIGTERM)
    finally:
        ros.close()
    assert rc == 0, err
    assert 'Traceback' not in err
    # the bag came round again: the stamps restart from step 0, every step is there
    assert any(b < a for a, b in itertools.pairwise(states))
    assert sorted(set(states)) == [T0 + k * PERIOD_NS for k in range(50)]
    assert states[:50] == [T0 + k * PERIOD_NS for k in range(50)]  # none lost, in order
    # --rate 5: one pass is published over (at least) the recorded span / 5
    with Reader(recorded[0]) as reader:
        span = max(t for c, t, _ in reader.messages() if c.topic == '/state') - min(
            t for c, t, _ in reader.messages() if c.topic == '/state')
    assert sent[49] - sent[0] >= 0.99 * span / 5
    assert sent[49] - sent[0] < span  # and faster than at rate 1


def test_play_errors_exit_2(recorded, tmp_path):
    cases = [
        (['bag', 'play', str(tmp_path / 'nope.mcap')], 'no such bag'),
        (['bag', 'play', str(recorded[0]), '--topics', '/joint_states'],
         'no topic /joint_states'),
    ]
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'junk' * 100)
    cases.append((['bag', 'play', str(junk)], 'truncated or corrupted'))
    for args, needle in cases:
        rc, out, err = finish(spawn(sioc(*args), 144, tmp_path))
        assert rc == 2, (args, err)
        assert out == '' and err.startswith('sioc: error: ') and needle in err, err
        assert 'Traceback' not in err


def test_demo_records_its_run(tmp_path):
    """``python -m sioc_ros.cli.demo --record BAG``: the live run in a bag; offline on that bag
    gives the dims and weights the live estimator published (recorded in the same bag)."""
    from sioc_ros.pipeline.live import published_dim

    out = tmp_path / 'demo.mcap'
    proc = spawn(['-m', 'sioc_ros.cli.demo', '--steps', '30', '--rate', '100', '--record',
                  str(out), '--figures', str(tmp_path / 'fig'), '--domain-id', '145'], 145,
                 tmp_path)
    rc, stdout, err = finish(proc, timeout=120)
    assert rc == 0, stdout + err
    assert f'recorded: {out}' in stdout
    demo = load_problem(config_path('demo'))
    records = bag.estimate_bag(demo, demo.estimator(), out, state_topic='/sioc_demo/state',
                               control_topic='/sioc_demo/control')
    reader = bag.open_reader(out)
    try:
        dims = [TS.deserialize_cdr(raw, c.msgtype).data for c, _, raw in bag.bag_messages(
            reader, out, ['/sioc_demo/sioc_estimator/intersection_dim'])]
        weights = [TS.deserialize_cdr(raw, c.msgtype).data for c, _, raw in bag.bag_messages(
            reader, out, ['/sioc_demo/sioc_estimator/weights'])]
        truth = [(c, TS.deserialize_cdr(raw, c.msgtype).data) for c, _, raw in
                 bag.bag_messages(reader, out, ['/sioc_demo/true_weights'])]
    finally:
        reader.close()
    # the latched truth, published before the recorder subscribed to it: recorded with
    # the publisher's reliable + transient-local offer
    assert len(truth) == 1, truth
    conn, data = truth[0]
    np.testing.assert_array_equal(data, demo.demo().q_true)
    assert [(q.reliability.name, q.durability.name) for q in conn.ext.offered_qos_profiles
            ] == [('RELIABLE', 'TRANSIENT_LOCAL')]
    size = demo.model.n + demo.model.n_f
    assert len(records) == 30
    assert dims == [published_dim(r, size) for r in records]
    identified = [r.weights for r in records if r.identified]
    assert len(weights) == len(identified) >= 1
    np.testing.assert_allclose(np.array(weights), np.array(identified), rtol=1e-12, atol=0.0)


def test_record_with_sim_time_stamps_bag_time(recorded, tmp_path):
    """``record --ros-args -p use_sim_time:=true`` during ``play --clock``: the receive
    stamps are the replayed clock, i.e. the original bag's times (to a clock tick)."""
    out = tmp_path / 'resim.db3'
    recorder = spawn(sioc('bag', 'record', str(out), '--topics', '/state', '/control',
                          '--ros-args', '-p', 'use_sim_time:=true'), 146, tmp_path)
    player = spawn(sioc('bag', 'play', str(recorded[0]), '--clock', '--wait-for-subscribers',
                        '1'), 146, tmp_path)
    # the player waits for every reliable message to be acknowledged before it ends: the
    # recorder has them all
    rc_play, _, err_play = finish(player, timeout=90)
    rc_rec, _, err_rec = finish(recorder, signal.SIGINT)
    assert rc_play == 0 and rc_rec == 0, err_play + err_rec
    assert 'fewer than' not in err_play  # the recorder subscribed while waiting
    with Reader(recorded[0]) as reader:
        original = {(c.topic, bytes(raw)): t for c, t, raw in reader.messages()}
    with Reader(out) as reader:
        again = [(c.topic, bytes(raw), t) for c, t, raw in reader.messages()]
    assert len(again) == len(original) == 100
    for topic, raw, t in again:  # the same bytes, stamped with the replayed bag time
        assert abs(t - original[(topic, raw)]) <= 250_000_000
