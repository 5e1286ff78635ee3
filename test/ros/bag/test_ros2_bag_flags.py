"""``sioc bag`` with ``ros2 bag``'s flags, over DDS (domain 231): ``record -o -a/-e
--exclude-regex``, ``play -p/--start-offset/--remap`` and the player services, and the
sub-command's usage for an unknown flag."""

from __future__ import annotations

import signal
import subprocess
import sys

import numpy as np
import pytest
from helpers_nodes import ROOT, RosNode, deep_qos, finish, spawn, stamp_of
from rosbags.rosbag2 import Reader

from sioc_ros.pipeline import bag

pytestmark = pytest.mark.ros

from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

DOMAIN = 231


def sioc(*args):
    return ['-m', 'sioc_ros.cli', *args]


def test_unknown_flag_prints_the_subcommands_usage():
    proc = subprocess.run([sys.executable, '-m', 'sioc_ros.cli', 'bag', 'play', 'x.mcap',
                           '--bogus'], capture_output=True, text=True, cwd=str(ROOT),
                          check=False)
    assert proc.returncode == 2
    assert proc.stderr.startswith('usage: sioc bag play')
    assert 'unrecognized arguments: --bogus' in proc.stderr


def test_record_all_and_regex_with_output_name(tmp_path):
    """``-o NAME -e RE --exclude-regex RE`` and ``-o NAME -a``: the topics selected on
    the graph, with what was published."""
    ros = RosNode('flag_talker', DOMAIN, tmp_path)
    pubs = {t: ros.node.create_publisher(Float64MultiArray, t, 10)
            for t in ('/sio_a', '/sio_b', '/other')}
    msg = Float64MultiArray(data=[1.0, 2.0])
    ros.node.create_timer(0.02, lambda: [p.publish(msg) for p in pubs.values()])
    regex = spawn(sioc('bag', 'record', '-o', str(tmp_path / 're.mcap'), '-e', '^/sio_',
                       '--exclude-regex', '_b$', '--duration', '4'), DOMAIN, tmp_path)
    every = spawn(sioc('bag', 'record', '-o', str(tmp_path / 'all.mcap'), '-a',
                       '--duration', '4'), DOMAIN, tmp_path)
    try:
        assert ros.spin_until(lambda: regex.poll() is not None and every.poll() is not None,
                              60)
    finally:
        ros.close()
        rc1, _, err1 = finish(regex, signal.SIGINT)
        rc2, _, err2 = finish(every, signal.SIGINT)
    assert rc1 == 0 and rc2 == 0, err1 + err2
    with Reader(tmp_path / 're.mcap') as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert set(counts) == {'/sio_a'} and counts['/sio_a'] > 10, counts
    with Reader(tmp_path / 'all.mcap') as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert {'/sio_a', '/sio_b', '/other'} <= set(counts), counts
    assert all(counts[t] > 10 for t in ('/sio_a', '/sio_b', '/other'))


def test_play_start_paused_offset_remap_and_services(tmp_path):
    """Paused: nothing arrives; ``~/play_next``: exactly one message, the first after the
    offset; ``~/resume``: the rest of the bag after the offset, on the remapped topic."""
    steps, period = 30, 0.1
    X, U = np.arange(steps * 3.0).reshape(steps, 3), np.ones((steps, 2))
    path = bag.write_trajectory(tmp_path / 'p.mcap', X, U, progress=False)
    start = bag.BagLayout().start_ns
    ros = RosNode('flag_listener', DOMAIN, tmp_path)
    states, controls = [], []
    ros.node.create_subscription(JointState, '/moved_state', states.append, deep_qos())
    ros.node.create_subscription(JointState, '/control', controls.append, deep_qos())
    proc = spawn(sioc('bag', 'play', str(path), '-p', '--start-offset', '1.0', '--remap',
                      '/state:=/moved_state', '--wait-for-subscribers', '1'),
                 DOMAIN, tmp_path)
    clients = {name: ros.node.create_client(Trigger, f'/sioc_bag_player/{name}')
               for name in ('play_next', 'resume')}

    def call(name):
        client = clients[name]
        assert client.wait_for_service(timeout_sec=30)
        future = client.call_async(Trigger.Request())
        assert ros.spin_until(future.done, 10)
        return future.result()

    try:
        assert call('play_next').success  # the player is up (and paused)
        ros.spin_for(1.0)
        first = (len(states), len(controls))
        ros.spin_for(1.0)  # paused: nothing more
        paused = (len(states), len(controls))
        assert call('resume').success
        assert not call('play_next').success  # not paused any more
        assert ros.spin_until(lambda: proc.poll() is not None, 30)
        ros.spin_for(0.5)
    finally:
        ros.close()
        rc, _, err = finish(proc, signal.SIGINT)
    assert rc == 0, err
    skipped = round(1.0 / period)
    assert sum(first) == 1 and paused == first
    stamps = [stamp_of(m.header) for m in states]
    assert stamps == [start + round(k * period * 1e9) for k in range(skipped, steps)]
    assert [list(m.position) for m in states] == X[skipped:].tolist()
    assert len(controls) == steps - skipped
