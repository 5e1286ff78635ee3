"""Helpers of the node tests: child processes with the network rule, an in-process node.

Every ROS process follows the rule: loopback-only discovery, the test's own
``ROS_DOMAIN_ID`` (110-139 for the issue-3 tests), its own ``ROS_LOG_DIR``.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from sioc_ros.cli.rosenv import ros_env

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config'


def spawn(args, domain_id, tmp_path, env_extra=None):
    """``python ARGS`` (e.g. ``['-m', 'sioc_ros.nodes.estimator', ...]``) with the rule."""
    env = ros_env(domain_id, str(Path(tmp_path) / f'roslog{domain_id}'))
    env.update(env_extra or {})
    args = [str(a) for a in args]
    cmd = args if os.path.isabs(args[0]) and not args[0].endswith('.py') else [
        sys.executable, *args]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            cwd=str(ROOT))


def node_cmd(module, config, *extra):
    """Arguments of ``python -m sioc_ros.<module> --ros-args --params-file CONFIG ...``."""
    return ['-m', f'sioc_ros.{module}', '--ros-args', '--params-file', str(config), *extra]


def finish(proc, sig=None, timeout=15.0, fail_on_hang=False):
    """Optionally signal, then wait; returns ``(rc, stdout, stderr)`` as text.

    A process still running after ``timeout`` is killed (and, with ``fail_on_hang``, the
    test fails there, naming the command).
    """
    if sig is not None and proc.poll() is None:
        proc.send_signal(sig)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        if fail_on_hang:
            import pytest

            pytest.fail(f'process did not end: {proc.args}\n{err.decode(errors="replace")}')
    return proc.returncode, out.decode(errors='replace'), err.decode(errors='replace')


def stop_all(*procs):
    """SIGINT every process still running (test clean-up), then SIGKILL stragglers."""
    for proc in procs:
        if proc is not None and proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    for proc in procs:
        if proc is not None:
            finish(proc)


class RosNode:
    """An rclpy node in this process, in its own context and domain."""

    def __init__(self, name, domain_id, log_dir, namespace=''):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        os.environ.setdefault('ROS_LOG_DIR', str(log_dir))
        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context, namespace=namespace)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, predicate, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return predicate()

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


def wait_heard(ros, diags, timeout=30.0):
    """Until a ``/diagnostics`` message (appended to ``diags``) arrives after this call.

    A message delivered proves that the estimator's participant has matched this node's
    readers, so its volatile outputs (``~/intersection_dim``) reach us from then on. Seeing
    the estimator's publishers here (``get_publisher_count``) proves only our side.
    """
    count = len(diags)
    return ros.spin_until(lambda: len(diags) > count, timeout)


def deep_qos(depth=10000):
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)


def latched_qos():
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def stamp_of(header):
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def joint_states(stamp, x=None, u=None, velocity=None):
    """A JointState stamped ``stamp`` (ns) with position ``x`` or effort ``u``."""
    from builtin_interfaces.msg import Time
    from sensor_msgs.msg import JointState

    msg = JointState()
    msg.header.stamp = Time(sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000)
    if x is not None:
        msg.position = [float(v) for v in x]
    if velocity is not None:
        msg.velocity = [float(v) for v in velocity]
    if u is not None:
        msg.effort = [float(v) for v in u]
    return msg


def diag_values(array, suffix):
    """Key/values of the status whose name ends with ``suffix`` in a DiagnosticArray."""
    for status in array.status:
        if status.name.endswith(suffix):
            return {kv.key: kv.value for kv in status.values}, status
    return None, None


class Capture:
    """Everything the estimator (in namespace ``ns``) and the demo publisher put on the wire.

    ``states`` and ``controls`` hold ``(stamp ns, values)``; in ``mode='array'`` the stamp
    is the middleware's source timestamp.
    """

    def __init__(self, ros, mode='stamped', ns=''):
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray, UInt32

        node = ros.node
        self.dims, self.weights, self.stds, self.covs = [], [], [], []
        self.truth, self.diags, self.states, self.controls = [], [], [], []
        out = f'{ns}/sioc_estimator'
        self.dim_sub = node.create_subscription(
            UInt32, f'{out}/intersection_dim', lambda m: self.dims.append(m.data), deep_qos())
        deep_latched = latched_qos()
        deep_latched.depth = 10000  # every estimate, not only the latest
        self.weights_sub = node.create_subscription(
            Float64MultiArray, f'{out}/weights', self.weights.append, deep_latched)
        node.create_subscription(Float64MultiArray, f'{out}/weights_std', self.stds.append,
                                 deep_latched)
        node.create_subscription(Float64MultiArray, f'{out}/weights_covariance',
                                 self.covs.append, deep_latched)
        node.create_subscription(Float64MultiArray, f'{ns}/true_weights', self.truth.append,
                                 deep_latched)
        node.create_subscription(DiagnosticArray, '/diagnostics', self.diags.append, 100)
        if mode == 'stamped':
            node.create_subscription(JointState, f'{ns}/state', lambda m: self.states.append(
                (stamp_of(m.header), list(m.position))), deep_qos())
            node.create_subscription(JointState, f'{ns}/control', lambda m: self.controls.append(
                (stamp_of(m.header), list(m.effort))), deep_qos())
        else:
            node.create_subscription(Float64MultiArray, f'{ns}/state', lambda m, i:
                                     self.states.append((i['source_timestamp'], list(m.data))),
                                     deep_qos())
            node.create_subscription(Float64MultiArray, f'{ns}/control', lambda m, i:
                                     self.controls.append((i['source_timestamp'],
                                                           list(m.data))), deep_qos())

    def wait_estimator(self, ros, timeout=30):
        """Until the estimator's outputs are discovered here and its side has matched us
        too (a diagnostics message arrived): volatile topics lose earlier messages."""
        return (ros.spin_until(lambda: self.dim_sub.get_publisher_count() >= 1
                               and self.weights_sub.get_publisher_count() >= 1, timeout)
                and wait_heard(ros, self.diags, timeout))

    def last_diag(self, suffix):
        """Key/values and status of the latest diagnostics' status ending with ``suffix``."""
        return diag_values(self.diags[-1], suffix) if self.diags else (None, None)


def rel_err(w, q):
    w, q = np.asarray(w, float), np.asarray(q, float)
    return float(np.linalg.norm(w - q) / np.linalg.norm(q))
