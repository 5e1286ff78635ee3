"""``sioc bag record`` / ``play`` keep what rosbag2 keeps, over real DDS (domains 200-209).

- ``/clock`` from ``play --clock`` under CPU load (two busy processes on the two cores):
  never backwards, within the bag, reaching its end;
- ``record``: a topic first seen through a subscriber only is subscribed once a
  publisher exists, with the QoS the publishers offer (a transient-local publisher that
  appears later: its latched message is recorded), a later publisher the request cannot
  serve makes the recorder subscribe again, ``offered_qos_profiles`` are stored;
- ``play`` offers the recorded QoS (a late transient-local subscriber gets the latched
  message).

Every ROS process follows the network rule (loopback-only discovery, a private domain,
its own log directory); the tests wait for events (matching, acknowledgements), never
for a fixed time before they assert.
"""

from __future__ import annotations

import itertools
import signal
import subprocess
import sys

import numpy as np
import pytest
from helpers_nodes import RosNode, finish, spawn
from rosbags.rosbag2 import Reader

from sioc_ros.pipeline import bag

pytestmark = pytest.mark.ros

from rclpy.duration import Duration  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from std_msgs.msg import String  # noqa: E402


def sioc(*args):
    return ['-m', 'sioc_ros.cli', *args]


def qos(reliable=True, latched=False, depth=10):
    return QoSProfile(depth=depth,
                      reliability=(ReliabilityPolicy.RELIABLE if reliable
                                   else ReliabilityPolicy.BEST_EFFORT),
                      durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                  else DurabilityPolicy.VOLATILE))


def test_clock_under_cpu_load_never_goes_backwards(tmp_path):
    """``play --clock 200 -r 3`` while two busy loops hold both cores."""
    rng = np.random.default_rng(0)
    path = bag.write_trajectory(tmp_path / 'run.mcap', rng.normal(size=(600, 3)),
                                rng.normal(size=(600, 2)),
                                layout=bag.BagLayout(period=0.02))
    with Reader(path) as reader:
        start, end = reader.start_time, reader.end_time - 1  # rosbags: end is last + 1
    hogs = [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(2)]
    ros = RosNode('clock_check', 200, tmp_path)
    try:
        clocks = []
        ros.node.create_subscription(
            Clock, '/clock', lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec),
            qos(reliable=False, depth=10000))
        player = spawn(sioc('bag', 'play', str(path), '--clock', '200', '-r', '3',
                            '--wait-for-subscribers', '1'), 200, tmp_path)
        assert ros.spin_until(lambda: player.poll() is not None, 120), 'play did not end'
        # the last /clock is the last message's time: wait for it (best effort: or the end)
        ros.spin_until(lambda: clocks and clocks[-1] == end, 5)
        rc, _, err = finish(player)
    finally:
        ros.close()
        for hog in hogs:
            hog.kill()
            hog.wait()
    assert rc == 0, err
    assert len(clocks) > 100
    backwards = sum(b < a for a, b in itertools.pairwise(clocks))
    assert backwards == 0, f'/clock went backwards {backwards} times in {len(clocks)}'
    assert start <= min(clocks) and max(clocks) <= end


def test_record_waits_for_a_publisher_and_adapts_to_its_qos(tmp_path):
    """The report: a topic seen only through a subscriber, then a transient-local
    publisher after the recorder started, then a volatile one."""
    out = tmp_path / 'latched'
    ros = RosNode('qos_check', 201, tmp_path)
    recorder = None
    try:
        # a subscriber only: the topic exists on the graph, with no publisher
        heard = []
        ros.node.create_subscription(String, '/latched', heard.append,
                                     qos(reliable=False))
        recorder = spawn(sioc('bag', 'record', str(out), '--topics', '/latched'), 201,
                         tmp_path)
        # the recorder is up and sees the subscriber-only topic (it would subscribe now,
        # best effort + volatile, if it did not wait for a publisher)
        assert ros.spin_until(lambda: 'sioc_bag_recorder' in ros.node.get_node_names(), 30)
        ros.spin_for(1.0)
        assert ros.node.count_subscribers('/latched') == 1  # ours: the recorder waits
        latched = ros.node.create_publisher(String, '/latched', qos(latched=True, depth=1))
        latched.publish(String(data='latched before anyone asked'))
        # the recorder subscribes (reliable, transient-local) and gets the latched sample
        assert ros.spin_until(lambda: latched.get_subscription_count() >= 2, 30)
        assert latched.wait_for_all_acked(Duration(seconds=10))
        # a volatile publisher appears: the transient-local request cannot serve it
        plain = ros.node.create_publisher(String, '/latched', qos())
        assert ros.spin_until(lambda: plain.get_subscription_count() >= 2, 30), \
            'the recorder did not subscribe again for the volatile publisher'
        for k in range(5):
            plain.publish(String(data=f'volatile {k}'))
        assert plain.wait_for_all_acked(Duration(seconds=10))
    finally:
        ros.close()
        rc, _, err = finish(recorder, signal.SIGINT, timeout=30)
    assert rc == 0, err
    assert 'Traceback' not in err
    assert ("subscribed to '/latched' [std_msgs/msg/String] (reliable, transient-local)"
            in err)
    assert 'subscribed again' in err and '(reliable, volatile)' not in err.split(
        'subscribed again')[0].rsplit('\n', 1)[-1]
    with Reader(out) as reader:
        (conn,) = reader.connections
        # what the publisher offered then (discovery carries no history: depth 0, as in
        # the bags ros2 bag record writes)
        (offered,) = conn.ext.offered_qos_profiles
        assert (offered.reliability.name, offered.durability.name) == ('RELIABLE',
                                                                        'TRANSIENT_LOCAL')
        msgs = [bag.typestore().deserialize_cdr(raw, conn.msgtype).data
                for _, _, raw in reader.messages()]
    assert msgs == ['latched before anyone asked'] + [f'volatile {k}' for k in range(5)]


def test_play_offers_the_recorded_qos(tmp_path):
    """A latched topic plays reliable + transient-local with its recorded depth (1): a
    subscriber that comes after the messages were published gets the last one; a best
    effort topic plays best effort."""
    path = tmp_path / 'latched.mcap'
    store = bag.typestore()

    def text(data):
        return bytes(store.serialize_cdr(store.types['std_msgs/msg/String'](data=data),
                                         'std_msgs/msg/String'))

    with bag.BagWriter(path) as writer:
        writer.add_topic('/truth', 'std_msgs/msg/String',
                         [bag.default_qos(depth=1, transient_local=True)])
        writer.add_topic('/data', 'std_msgs/msg/String', [bag.default_qos(reliable=False)])
        for k in range(3):
            writer.write('/truth', bag.DEFAULT_START_NS + k, text(f'truth {k}'))
        # a minute later: the player stays up (and its latched samples with it) meanwhile
        writer.write('/data', bag.DEFAULT_START_NS + 60 * 10**9, text('data'))
    ros = RosNode('play_qos', 202, tmp_path)
    early, late = [], []
    ros.node.create_subscription(String, '/truth', lambda m: early.append(m.data), qos())
    ros.node.create_subscription(String, '/data', lambda _: None, qos(reliable=False))
    player = spawn(sioc('bag', 'play', str(path), '--wait-for-subscribers', '1'), 202,
                   tmp_path)
    try:
        assert ros.spin_until(lambda: len(early) == 3, 60), early  # all three published
        (truth,) = ros.node.get_publishers_info_by_topic('/truth')
        assert truth.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
        assert truth.qos_profile.reliability == ReliabilityPolicy.RELIABLE
        (data,) = ros.node.get_publishers_info_by_topic('/data')
        assert data.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
        assert data.qos_profile.durability == DurabilityPolicy.VOLATILE
        # the player now waits a minute for /data: a late transient-local subscriber
        ros.node.create_subscription(String, '/truth', lambda m: late.append(m.data),
                                     qos(latched=True))
        assert ros.spin_until(lambda: late, 30), 'the late subscriber got nothing'
        ros.spin_until(lambda: len(late) > 1, 1.0)  # (any more would come at once)
    finally:
        ros.close()
        rc, _, err = finish(player, signal.SIGTERM)
    assert rc == 0 and 'Traceback' not in err, err
    assert late == ['truth 2']  # depth 1: only the latest, as from the original publisher
