"""Clean exits: SIGINT and SIGTERM at each phase of every command and node.

Each process is spawned (network rule: loopback-only discovery, a private domain
210-219, its own log directory), observed until it is in the phase (an event: a line it
printed, its endpoints on the graph, messages it published), then signalled. Required:
the documented exit code, no ``Traceback`` on stderr, and any bag it wrote readable.

Exit codes: ``sioc bag record`` / ``sioc bag play``, the estimator and the demo publisher
0 (the signal is their normal end); ``sioc estimate`` interrupted 128 + the signal
(130 / 143, ``sioc: interrupted (SIGINT)``); the demo launcher 1 (the run did not
complete), its nodes stopped.
"""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time

import numpy as np
import pytest
from helpers_nodes import CONFIG, RosNode, deep_qos, node_cmd, spawn
from rosbags.rosbag2 import Reader

from sioc_ros.pipeline import bag

pytestmark = pytest.mark.ros

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import UInt32  # noqa: E402

SIM1 = CONFIG / 'sim1.yaml'
SIGNALS = [signal.SIGINT, signal.SIGTERM]


class Watched:
    """A spawned process whose stdout and stderr lines are collected as they come."""

    def __init__(self, args, domain, tmp_path):
        self.proc = spawn(args, domain, tmp_path)
        self.out: list[str] = []
        self.err: list[str] = []
        self._threads = [threading.Thread(target=self._read, args=(pipe, lines), daemon=True)
                         for pipe, lines in ((self.proc.stdout, self.out),
                                             (self.proc.stderr, self.err))]
        for thread in self._threads:
            thread.start()

    @staticmethod
    def _read(pipe, lines):
        for raw in iter(pipe.readline, b''):
            lines.append(raw.decode(errors='replace'))

    def said(self, text, where='err'):
        return any(text in line for line in (self.err if where == 'err' else self.out))

    def wait_said(self, text, timeout=60, where='err', ros=None):
        """Until a line holds ``text`` (spinning ``ros`` meanwhile); False on a timeout."""
        end = time.monotonic() + timeout
        while time.monotonic() < end and self.proc.poll() is None:
            if self.said(text, where):
                return True
            if ros is not None:
                ros.executor.spin_once(timeout_sec=0.02)
            else:
                time.sleep(0.02)
        return self.said(text, where)

    def stop(self, sig, timeout=30):
        """Signal, wait; returns (rc, stdout, stderr). A hang kills it and fails the test."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            pytest.fail(f'{self.proc.args} did not end after {sig!r}:\n{"".join(self.err)}')
        for thread in self._threads:
            thread.join(timeout=10)
        return self.proc.returncode, ''.join(self.out), ''.join(self.err)

    def kill(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def clean(rc, err, expected=0):
    assert rc == expected, err
    assert 'Traceback' not in err, err


def readable(path):
    with Reader(path) as reader:
        return {c.topic: c.msgcount for c in reader.connections}, sum(
            1 for _ in reader.messages())


def sioc(*args):
    return ['-m', 'sioc_ros.cli', *args]


@pytest.mark.parametrize('sig', SIGNALS, ids=['SIGINT', 'SIGTERM'])
def test_while_waiting(sig, tmp_path):
    """Recorder with no publisher, player waiting for subscribers and in --delay, the
    estimator with no input, the demo publisher waiting for its subscribers."""
    domain = 210 + (sig == signal.SIGTERM)
    played = bag.write_trajectory(tmp_path / 'p.mcap', np.ones((5, 3)), np.ones((5, 2)),
                                  layout=bag.BagLayout('/played', '/played_u'))
    delayed = bag.write_trajectory(tmp_path / 'd.mcap', np.ones((5, 3)), np.ones((5, 2)),
                                   layout=bag.BagLayout('/delayed', '/delayed_u'))
    ros = RosNode('waiting_check', domain, tmp_path)
    diags = []
    ros.node.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 10)
    procs = {
        'record': Watched(sioc('bag', 'record', str(tmp_path / 'rec.mcap'), '--topics',
                               '/nobody'), domain, tmp_path),
        'play': Watched(sioc('bag', 'play', str(played), '--wait-for-subscribers', '3'),
                        domain, tmp_path),
        'delay': Watched(sioc('bag', 'play', str(delayed), '--delay', '120'), domain, tmp_path),
        'estimator': Watched(node_cmd('nodes.estimator', SIM1, '-p', 'diagnostics.period:=0.2'),
                             domain, tmp_path),
        'demo_lqr': Watched(node_cmd('nodes.demo_lqr', SIM1, '-p',
                                     'demo.wait_for_subscribers:=5'), domain, tmp_path),
    }
    try:
        assert ros.spin_until(lambda: 'sioc_bag_recorder' in ros.node.get_node_names(), 60)
        assert ros.spin_until(lambda: ros.node.count_publishers('/played') >= 1, 60)
        assert ros.spin_until(lambda: ros.node.count_publishers('/delayed') >= 1, 60)
        assert ros.spin_until(lambda: diags, 60), 'the estimator never spun'
        assert procs['demo_lqr'].wait_said('LQR demo:', ros=ros)
        assert ros.spin_until(lambda: ros.node.count_publishers('/state') >= 1, 60)
        results = {name: w.stop(sig) for name, w in procs.items()}
    finally:
        ros.close()
        for w in procs.values():
            w.kill()
    for name, (rc, _, err) in results.items():
        assert rc == 0 and 'Traceback' not in err, (name, err)
    assert readable(tmp_path / 'rec.mcap') == ({}, 0)  # closed: an empty, valid bag
    assert 'published 0 messages' in results['play'][2]
    assert 'published 0 messages' in results['delay'][2]


@pytest.mark.parametrize('sig', SIGNALS, ids=['SIGINT', 'SIGTERM'])
def test_while_playing_and_recording(sig, tmp_path):
    """A 15 s bag plays into a recorder: signal the recorder mid-recording, then the
    player mid-play."""
    domain = 212 + (sig == signal.SIGTERM)
    rng = np.random.default_rng(0)
    source = bag.write_trajectory(tmp_path / 'long.mcap', rng.normal(size=(1500, 3)),
                                  rng.normal(size=(1500, 2)),
                                  layout=bag.BagLayout(period=0.01))
    out = tmp_path / 'rec'
    ros = RosNode('playing_check', domain, tmp_path)
    got = []
    ros.node.create_subscription(JointState, '/state', got.append, deep_qos(2000))
    recorder = Watched(sioc('bag', 'record', str(out), '--topics', '/state', '/control'),
                       domain, tmp_path)
    player = Watched(sioc('bag', 'play', str(source), '--wait-for-subscribers', '1'),
                     domain, tmp_path)
    try:
        assert recorder.wait_said("subscribed to '/control'", ros=ros)
        assert ros.spin_until(lambda: len(got) >= 100, 60), 'nothing played'
        rc_rec, _, err_rec = recorder.stop(sig)
        assert player.proc.poll() is None  # still playing
        rc_play, _, err_play = player.stop(sig)
    finally:
        ros.close()
        recorder.kill()
        player.kill()
    clean(rc_rec, err_rec)
    clean(rc_play, err_play)
    assert '(interrupted)' in err_play
    counts, total = readable(out)
    assert total > 0 and total == sum(counts.values())
    assert f'sioc bag record: {total} messages' in err_rec


@pytest.mark.parametrize('sig', SIGNALS, ids=['SIGINT', 'SIGTERM'])
def test_while_estimating(sig, tmp_path):
    """``sioc estimate`` on a bag of 40 000 messages, signalled at its 10 % progress line."""
    rng = np.random.default_rng(1)
    path = bag.write_trajectory(tmp_path / 'big.mcap', rng.normal(size=(20000, 3)),
                                rng.normal(size=(20000, 2)))
    est = Watched(sioc('estimate', str(SIM1), '--data', str(path)), 214, tmp_path)
    try:
        assert est.wait_said('bag:  10.0%'), ''.join(est.err)
        rc, out, err = est.stop(sig)
    finally:
        est.kill()
    clean(rc, err, 128 + sig)
    assert err.splitlines()[-1] == f'sioc: interrupted ({signal.Signals(sig).name})'
    assert out == ''


@pytest.mark.parametrize('sig', SIGNALS, ids=['SIGINT', 'SIGTERM'])
def test_nodes_while_estimating_and_publishing(sig, tmp_path):
    """The estimator mid-stream, then the demo publisher still publishing."""
    domain = 215 + (sig == signal.SIGTERM)
    ros = RosNode('nodes_check', domain, tmp_path)
    dims, states = [], []
    ros.node.create_subscription(UInt32, '/sioc_estimator/intersection_dim', dims.append,
                                 deep_qos(10000))
    ros.node.create_subscription(JointState, '/state', states.append, deep_qos(10000))
    ros.node.create_subscription(JointState, '/control', lambda _: None, deep_qos(10000))
    est = Watched(node_cmd('nodes.estimator', SIM1), domain, tmp_path)
    demo = Watched(node_cmd('nodes.demo_lqr', SIM1, '-p', 'demo.rate:=200.0',
                            '-p', 'demo.wait_for_subscribers:=2'), domain, tmp_path)
    try:
        assert ros.spin_until(lambda: len(dims) >= 20, 60), 'no estimation'
        rc_est, _, err_est = est.stop(sig)
        seen = len(states)
        assert ros.spin_until(lambda: len(states) > seen + 10, 30)  # still publishing
        rc_demo, _, err_demo = demo.stop(sig)
    finally:
        ros.close()
        est.kill()
        demo.kill()
    clean(rc_est, err_est)
    clean(rc_demo, err_demo)


@pytest.mark.parametrize('sig', SIGNALS, ids=['SIGINT', 'SIGTERM'])
def test_demo_launcher(sig, tmp_path):
    """``python -m sioc_ros.cli.demo`` mid-run: exit 1, no traceback, its nodes stopped."""
    demo = Watched(['-m', 'sioc_ros.cli.demo', '--steps', '5000', '--rate', '100',
                    '--figures', str(tmp_path / 'fig'),
                    '--domain-id', str(217 + (sig == signal.SIGTERM))], 217, tmp_path)
    try:
        assert demo.wait_said('step   20', where='out'), ''.join(demo.out + demo.err)
        rc, out, err = demo.stop(sig, timeout=60)
    finally:
        demo.kill()
    clean(rc, err, 1)
    assert 'interrupted' in err
    pids = [int(w.split()[2]) for w in out.split('processes ended: ')[1].splitlines()[0]
            .split(', ')]
    for pid in pids:  # its estimator and publisher are gone
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
