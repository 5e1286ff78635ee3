"""The live SIOC estimator node ``sioc_estimator`` (console script ``estimator``).

Subscribes (relative names: a namespace or a remap moves them)
    ``state``, ``control``: ``sensor_msgs/JointState`` paired by ``header.stamp``
    (``input.mode: stamped``, default; state from ``position`` [+ ``velocity`` with
    ``input.velocity``], control from ``effort``) or ``std_msgs/Float64MultiArray``
    paired in arrival order (``input.mode: array``).
Publishes
    ``~/intersection_dim`` (``std_msgs/UInt32``) on every processed pair: the dimension
    of the intersection Ω after the pair, eqs. (10)-(16); ``N = n + n_f`` when the
    cycle holds no constraint (first pair, reinitialisation, skip; eq. 18).
    ``~/weights`` (``std_msgs/Float64MultiArray``, transient-local) on every
    identification: the normalised q̂ (eq. 17), one layout label per weight.
    ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``) every ``diagnostics.period``.
Service
    ``~/reset`` (``std_srvs/Trigger``): clear the estimator.

Parameters: the problem-file keys (``--ros-args --params-file FILE``, ``-p`` overrides),
validated at start with :func:`sioc_core.problem.problem_from_params`; a bad value logs
the parameter's name and the node exits with code 2. All math is in ``sioc_core``;
message handling is :class:`sioc_ros.pipeline.live.LiveEstimator`.
"""

from __future__ import annotations

import sys
import time
from typing import TYPE_CHECKING, Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos_overriding_options import QoSOverridingOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, UInt32
from std_srvs.srv import Trigger

from sioc_core.errors import ConfigError
from sioc_ros.nodes.common import (
    DIAGNOSTICS_QOS,
    LATCHED_QOS,
    data_qos,
    node_problem,
    refuse_changes,
    run,
    weights_message,
)
from sioc_ros.pipeline.convert import (
    MessageError,
    control_from_joint_state,
    stamp_ns,
    state_from_joint_state,
    vector_from_multiarray,
)
from sioc_ros.pipeline.live import LiveEstimator, Processed, published_dim

if TYPE_CHECKING:
    from collections.abc import Sequence

__all__ = ['NODE_NAME', 'EstimatorNode', 'main']

NODE_NAME = 'sioc_estimator'


class EstimatorNode(Node):
    """ROS 2 wrapper of :class:`sioc_ros.pipeline.live.LiveEstimator` (see the module docstring).

    Raises
    ------
    ConfigError
        At construction, naming the first bad parameter.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, automatically_declare_parameters_from_overrides=True,
                         **kwargs)
        problem = node_problem(self)
        try:
            self.live = LiveEstimator(problem)
        except ValueError as exc:
            raise ConfigError('input.velocity', str(exc).split(': ', 1)[-1]) from None
        refuse_changes(self)
        s = self.live.settings
        # the events executor cannot deliver message info (array mode needs its stamps)
        self.executor_kind = ('events' if problem.params['node.executor'] == 'events'
                              and s.mode == 'stamped' else 'single')
        self.n, self.m = problem.model.n, problem.model.m
        self.labels = list(problem.model.labels)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.live.start(time.monotonic())
        overridable = QoSOverridingOptions.with_default_policies()
        if s.mode == 'stamped':
            self.state_sub = self.create_subscription(
                JointState, 'state', self.state_callback, data_qos(s.qos_depth),
                qos_overriding_options=overridable)
            self.control_sub = self.create_subscription(
                JointState, 'control', self.control_callback, data_qos(s.qos_depth),
                qos_overriding_options=overridable)
        else:
            # No stamps: pair in arrival order; the publish (source) time of each sample
            # from the middleware is its stamp for missing-step detection.
            self.state_sub = self.create_subscription(
                Float64MultiArray, 'state', self.state_array_callback,
                data_qos(s.qos_depth), qos_overriding_options=overridable)
            self.control_sub = self.create_subscription(
                Float64MultiArray, 'control', self.control_array_callback,
                data_qos(s.qos_depth), qos_overriding_options=overridable)
        # one UInt32 per pair: reliable, deep enough for bursts (volatile)
        self.dim_pub = self.create_publisher(UInt32, '~/intersection_dim',
                                             data_qos(s.qos_depth))
        # the latest estimate, latched for late subscribers
        self.weights_pub = self.create_publisher(Float64MultiArray, '~/weights', LATCHED_QOS)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics',
                                                     DIAGNOSTICS_QOS)
        self.reset_srv = self.create_service(Trigger, '~/reset', self.reset_callback)
        # steady clock: diagnostics keep coming while a replayed /clock is paused
        self.diagnostics_timer = self.create_timer(s.diagnostics_period,
                                                   self.diagnostics_callback,
                                                   clock=self._steady)
        self._dim = UInt32()
        self._warned: set[str] = set()
        self.get_logger().info(
            f'{s.mode} input on {self.state_sub.topic_name}, {self.control_sub.topic_name}; '
            f'n={self.n}, m={self.m}, q = [{", ".join(self.labels)}], '
            f'method {problem.method}, {self.executor_kind} executor')

    # ------------------------------------------------------------------ input
    def _rejected(self, kind: str, exc: MessageError) -> None:
        self.live.reject(exc.reason, kind)
        topic = self.state_sub.topic_name if kind == 'state' else self.control_sub.topic_name
        self.get_logger().warning(f'{topic}: message dropped ({exc})',
                                  throttle_duration_sec=5.0)

    def state_callback(self, msg: JointState) -> None:
        """A stamped state: convert, pair, estimate."""
        try:
            x = state_from_joint_state(msg, self.n, self.live.settings.velocity)
        except MessageError as exc:
            self._rejected('state', exc)
            return
        self._publish(self.live.state(stamp_ns(msg.header), x))

    def control_callback(self, msg: JointState) -> None:
        """A stamped control: convert, pair, estimate."""
        try:
            u = control_from_joint_state(msg, self.m)
        except MessageError as exc:
            self._rejected('control', exc)
            return
        self._publish(self.live.control(stamp_ns(msg.header), u))

    def state_array_callback(self, msg: Float64MultiArray, info: dict[str, Any]) -> None:
        """An array-mode state (its stamp: the middleware's publish time)."""
        try:
            x = vector_from_multiarray(msg, self.n, 'state data')
        except MessageError as exc:
            self._rejected('state', exc)
            return
        self._publish(self.live.state(_source_ns(info, self._steady), x))

    def control_array_callback(self, msg: Float64MultiArray, info: dict[str, Any]) -> None:
        """An array-mode control."""
        try:
            u = vector_from_multiarray(msg, self.m, 'control data')
        except MessageError as exc:
            self._rejected('control', exc)
            return
        self._publish(self.live.control(_source_ns(info, self._steady), u))

    # ------------------------------------------------------------------ output
    def _publish(self, processed: list[Processed]) -> None:
        for item in processed:
            est = item.estimate
            self._dim.data = published_dim(est, self.live.N)
            self.dim_pub.publish(self._dim)
            if est.identified and est.weights is not None:
                self.weights_pub.publish(weights_message(est.weights, self.labels))
                self.live.mark_identified(time.monotonic())
                self.get_logger().info(
                    f'identified q = [{", ".join(f"{w:.6g}" for w in est.weights)}] '
                    f'(gap {est.gap:.3g}, {est.steps_in_cycle} steps in cycle)',
                    throttle_duration_sec=5.0)

    def diagnostics_callback(self) -> None:
        """Publish the ``input`` and ``estimate`` statuses."""
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        hardware_id = self.get_fully_qualified_name()
        for status in self.live.statuses(time.monotonic(), prefix=self.get_name()):
            array.status.append(DiagnosticStatus(
                level=bytes([status.level]), name=status.name, message=status.message,
                hardware_id=hardware_id,
                values=[KeyValue(key=k, value=v) for k, v in status.values]))
        self.diagnostics_pub.publish(array)

    def reset_callback(self, request: Trigger.Request,
                       response: Trigger.Response) -> Trigger.Response:
        """``~/reset``: clear the estimator (cycle, previous pair, estimate, pairing)."""
        del request
        pairs = self.live.counts['pairs'] - self.live.counts['pairs_at_reset']
        self.live.reset(time.monotonic())
        response.success = True
        response.message = f'estimator reset after {pairs} pairs'
        self.get_logger().info(response.message)
        return response


def _source_ns(info: dict[str, Any] | None, steady: Clock) -> int:
    """Publish time (ns) of an array-mode sample; the steady clock if unavailable."""
    stamp = int(info.get('source_timestamp', 0)) if info else 0
    return stamp if stamp > 0 else steady.now().nanoseconds


def main(args: Sequence[str] | None = None) -> int:
    """Console script ``estimator`` (``ros2 run sioc_ros estimator --ros-args ...``)."""
    return run(EstimatorNode, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
