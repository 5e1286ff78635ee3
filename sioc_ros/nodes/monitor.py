"""The live demo's listener: what the estimator publishes, and what the demo publisher sent."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from numpy.typing import NDArray
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import try_shutdown
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, UInt32

from sioc_ros.nodes.common import LATCHED_QOS, data_qos
from sioc_ros.nodes.outputs import read_estimate
from sioc_ros.nodes.signals import Stop

if TYPE_CHECKING:
    from collections.abc import Callable, Iterable

__all__ = ['INTERRUPTS', 'DemoMonitor']

#: The estimates, their std and covariance: transient-local as the estimator offers them,
#: and deep, so that a slow spin never overwrites one before it is read (they are paired
#: by their index: the estimator publishes one of each per identification).
ESTIMATES_QOS = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: What ends a spin on SIGINT / SIGTERM (Jazzy raises ExternalShutdownException).
INTERRUPTS = (KeyboardInterrupt, ExternalShutdownException)


def _fmt(values: Iterable[float]) -> str:
    return '[' + ' '.join(f'{v:8.5f}' for v in values) + ']'


class DemoMonitor:
    """The demo's listener node: dims, weights, truth, and the published states.

    Starts rclpy (``rclpy.init``) and shuts it down again in :meth:`close`. SIGINT and
    SIGTERM end :meth:`spin_until` with a ``KeyboardInterrupt``, raised between two spins
    from the :class:`~sioc_ros.nodes.signals.Stop` flag: rclpy's own handlers shut the
    context down from the signal (the next ``spin_once`` raised ``RCLError``), and an
    exception raised by a handler inside rclpy's message conversion came out as
    ``RuntimeError: Unable to convert call argument``. Later signals are ignored while the
    demo stops its nodes and writes its plot.
    """

    def __init__(self, n_f: int, mode: str, namespace: str,
                 joints: list[str] | None = None, with_std: bool = False) -> None:
        """``mode``: ``stamped``, ``array`` or ``joint_states`` (needs ``joints``).

        In ``joint_states`` mode the states are the position then the velocity of
        ``joints`` (in that order, found by name) and the controls their effort.
        ``with_std``: the estimator publishes a std with every estimate (the noisy-data
        method); each estimate's line is printed once its std has arrived too.
        """
        from rclpy.signals import SignalHandlerOptions  # noqa: PLC0415

        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        self.stop = Stop().install()
        self.node = Node('sioc_demo_monitor', namespace=namespace)
        self.dims: list[int] = []
        self.identified: list[tuple[int, NDArray[np.float64]]] = []  # (step, q̂)
        self.stds: list[NDArray[np.float64]] = []  # one per identification (noisy methods)
        self.covariances: list[NDArray[np.float64]] = []
        self.truth: NDArray[np.float64] | None = None
        self.truths: list[tuple[int, NDArray[np.float64]]] = []  # (from step, q): switches
        self.with_std = with_std
        # arrival times (steady clock) of the states and of the estimator's dims: its lag
        self.input_times: list[float] = []
        self.dim_times: list[float] = []
        self._printed = 0  # estimates printed so far
        self.xs: list[list[float]] = []
        self.us: list[list[float]] = []
        self.lines: list[str] = []
        self.malformed = 0  # messages that did not deserialise (dropped)
        self.n_f = n_f
        deep = data_qos(10000)
        self._dim_sub = self.node.create_subscription(
            UInt32, 'sioc_estimator/intersection_dim', self._dim, deep)
        # ~/estimate: the weights with their step, std and covariance in one message
        self._weights_sub = self.node.create_subscription(
            DiagnosticArray, 'sioc_estimator/estimate', self._estimate, ESTIMATES_QOS)
        self.node.create_subscription(Float64MultiArray, 'true_weights', self._truth,
                                      LATCHED_QOS)
        self.joints = list(joints or [])
        if mode == 'joint_states':
            self.node.create_subscription(JointState, 'joint_states', self._joint_states, deep)
        elif mode == 'stamped':
            self.node.create_subscription(JointState, 'state', self._state, deep)
            self.node.create_subscription(JointState, 'control', self._control, deep)
        else:
            self.node.create_subscription(Float64MultiArray, 'state', self._state_array, deep)
            self.node.create_subscription(Float64MultiArray, 'control', self._control_array,
                                          deep)

    def _dim(self, msg: UInt32) -> None:
        self.dim_times.append(time.monotonic())
        self.dims.append(int(msg.data))
        print(f'step {len(self.dims) - 1:4d}  dim {msg.data}', flush=True)

    def _estimate(self, msg: DiagnosticArray) -> None:
        """One ``~/estimate``: the step it identified at, q̂, its std and covariance."""
        est = read_estimate(msg)
        self.identified.append((est['step'], np.array(est['weights'], dtype=float)))
        if est['std'] is not None:
            self.stds.append(np.array(est['std'], dtype=float))
        if est['covariance'] is not None:
            self.covariances.append(np.array(est['covariance'], dtype=float))
        self._print_estimates()

    def _print_estimates(self) -> None:
        """One line per estimate: its own step, q̂, its error and (``with_std``) its std.

        The step is the estimate's (from ``~/estimate``), not the arrival order of topics.
        """
        while self._printed < len(self.identified):
            step, q = self.identified[self._printed]
            std = self.std_of(self._printed)
            self._printed += 1
            err = ''
            truth = self.truth
            if truth is not None and truth.shape == q.shape:
                size = float(np.linalg.norm(truth))
                err = f'  rel.err {np.linalg.norm(q - truth) / size:.1e}'
                if std is not None and std.shape == q.shape:
                    err += f'  rel.std {np.linalg.norm(std) / size:.1e}'
            print(f'  q̂ (step {step:4d}) = {_fmt(q)}{err}', flush=True)

    def std_of(self, i: int) -> NDArray[np.float64] | None:
        """The std of the ``i``-th identification (``None`` if the method gave none)."""
        return self.stds[i] if i < len(self.stds) else None

    def covariance_of(self, i: int) -> NDArray[np.float64] | None:
        """The covariance of the ``i``-th identification (``None`` if none)."""
        return self.covariances[i] if i < len(self.covariances) else None

    def _truth(self, msg: Float64MultiArray) -> None:
        self.truth = np.array(msg.data, dtype=float)
        self.truths.append((max(len(self.dims), 0), self.truth))

    def _state(self, msg: JointState) -> None:
        self.input_times.append(time.monotonic())
        self.xs.append(list(msg.position) + list(msg.velocity))

    def _joint_states(self, msg: JointState) -> None:
        where = {name: i for i, name in enumerate(msg.name)}
        if not all(j in where for j in self.joints):
            return
        idx = [where[j] for j in self.joints]
        self.input_times.append(time.monotonic())
        self.xs.append([msg.position[i] for i in idx] + [msg.velocity[i] for i in idx])
        self.us.append([msg.effort[i] for i in idx])

    def _state_array(self, msg: Float64MultiArray) -> None:
        self.input_times.append(time.monotonic())
        self.xs.append(list(msg.data))

    def _control(self, msg: JointState) -> None:
        self.us.append(list(msg.effort))

    def _control_array(self, msg: Float64MultiArray) -> None:
        self.us.append(list(msg.data))

    def lag(self) -> NDArray[np.float64]:
        """Seconds from each state's arrival here to its ``~/intersection_dim`` (per pair).

        Both arrive at this node, so the lag is the estimator's: its queue and its work
        per pair. Pairs are matched by order (the estimator publishes one dim per pair).
        """
        count = min(len(self.input_times), len(self.dim_times))
        return (np.asarray(self.dim_times[:count], dtype=np.float64)
                - np.asarray(self.input_times[:count], dtype=np.float64))

    def estimator_matched(self) -> bool:
        """The estimator's outputs are discovered by this node's subscriptions."""
        return (self._dim_sub.get_publisher_count() >= 1
                and self._weights_sub.get_publisher_count() >= 1)

    def spin_until(self, done: Callable[[], bool], timeout: float) -> bool:
        """Spin until ``done()`` is true (``True``) or ``timeout`` s have passed (``False``)."""
        end = time.monotonic() + timeout
        while not done():
            if self.stop:
                self.stop.ignore_further()
                raise KeyboardInterrupt
            if time.monotonic() > end:
                return False
            try:
                rclpy.spin_once(self.node, timeout_sec=0.05)
            except Exception as exc:  # rclpy raises RMWError when a buffer does not deserialise
                if 'deserialize' not in str(exc):
                    raise
                self.malformed += 1  # a malformed message: counted, dropped, go on
        return True

    def close(self) -> None:
        """Destroy the node and shut rclpy down."""
        self.node.destroy_node()
        try_shutdown()
