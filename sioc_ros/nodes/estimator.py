"""The live SIOC estimator node ``sioc_estimator`` (console script ``estimator``).

Subscribes (relative names: a namespace or a remap moves them)
    ``input.mode: stamped`` (default): ``state`` and ``control``, ``sensor_msgs/JointState``
    paired by ``header.stamp``; x from ``position`` [+ ``velocity`` with
    ``input.velocity``], u from ``effort`` (by joint name when ``input.state_joints`` /
    ``input.control_joints`` are given, else by position).
    ``input.mode: joint_states``: one topic ``joint_states`` (``sensor_msgs/JointState``,
    as robot drivers publish it); each message is a pair: x = ``position`` [then
    ``velocity``] of ``input.state_joints``, u = ``effort`` of ``input.control_joints``,
    matched by name in any order, other joints ignored.
    ``input.mode: array``: ``state`` and ``control``, ``std_msgs/Float64MultiArray``
    paired in arrival order.
    QoS: best effort by default (matches reliable and best-effort publishers; see
    :func:`sioc_ros.nodes.common.input_qos`), ``input.reliability: reliable`` on request;
    an incompatible publisher is an ERROR in diagnostics, naming the policy.
    Every input subscription is raw: a buffer that does not deserialise is counted
    (``rejected.malformed``) and dropped, never an exception out of the executor.
Executor (``node.executor``): ``single`` by default, so /diagnostics and ``~/reset`` stay
    responsive under a flood (docs/nodes.md, "Executor and overload"); pairs lost are
    counted from the stamps' gaps (``pairs_lost``).
Publishes
    ``~/intersection_dim`` (``std_msgs/UInt32``) on every processed pair: the dimension
    of the intersection Ω after the pair, eqs. (10)-(16); ``N = n + n_f`` when the
    cycle holds no constraint (first pair, reinitialisation, skip; eq. 18).
    ``~/weights`` (``std_msgs/Float64MultiArray``, transient-local) on every
    identification: the normalised q̂ (eq. 17), one layout label per weight.
    ``~/weights_std`` and ``~/weights_covariance`` (``Float64MultiArray``,
    transient-local) with it whenever the estimate carries an uncertainty (the noisy-data
    estimator): the standard errors in the layout of ``~/weights`` (0 for the known
    element) and the ``n_f × n_f`` covariance (row-major, layout ``row``, ``column``,
    then the labels).
    ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``) every ``diagnostics.period``:
    statuses ``<node FQN>: input`` and ``<node FQN>: estimate``.
Service
    ``~/reset`` (``std_srvs/Trigger``): clear the estimator.

Parameters: the problem-file keys (``--ros-args --params-file FILE``, ``-p`` overrides),
validated at start with :func:`sioc_core.problem.problem_from_params` and then all
declared read-only with descriptors (:func:`sioc_ros.nodes.common.node_problem`); a bad
value logs the parameter's name and the node exits with code 2. All math is in
``sioc_core``; message handling is :class:`sioc_ros.pipeline.live.LiveEstimator`.
"""

from __future__ import annotations

import inspect
import sys
import threading
import time
from typing import TYPE_CHECKING, Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import Clock, JumpThreshold
from rclpy.clock_type import ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from sioc_ros.nodes.common import DIAGNOSTICS_QOS, STOP, input_qos, node_problem, run
from sioc_ros.nodes.inputs import InputSubscriptions, decode, joint_state_view, source_ns
from sioc_ros.nodes.outputs import clock_jumped, destroy_entities, wait_for_string
from sioc_ros.nodes.publishers import EstimatePublishers
from sioc_ros.nodes.runtime import ESTIMATOR_KEYS, RUNTIME_KEYS, RuntimeParameters
from sioc_ros.nodes.throttle import LOG_EVERY, LogThrottle
from sioc_ros.pipeline.convert import MessageError, parse_joint_state, vector_from_multiarray
from sioc_ros.pipeline.live import LiveEstimator

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

    from rclpy.clock import TimeJump
    from rclpy.impl.rcutils_logger import RcutilsLogger
    from rclpy.publisher import Publisher
    from rclpy.qos import QoSProfile
    from rclpy.service import Service
    from rclpy.subscription import Subscription
    from rclpy.timer import Timer

__all__ = ['LOG_EVERY', 'NODE_NAME', 'EstimatorNode', 'main']

NODE_NAME = 'sioc_estimator'


class EstimatorNode(Node):
    """ROS 2 wrapper of :class:`sioc_ros.pipeline.live.LiveEstimator` (see the module docstring).

    Its parts: the raw input subscriptions and their publishers' health
    (:class:`~sioc_ros.nodes.inputs.InputSubscriptions`), the outputs
    (:class:`~sioc_ros.nodes.publishers.EstimatePublishers`), the parameters settable
    while it runs (:class:`~sioc_ros.nodes.runtime.RuntimeParameters`); the node itself
    converts each message, hands it to the estimator, serves ``~/reset`` and publishes
    the diagnostics.

    Raises
    ------
    ConfigError
        At construction, naming the first bad parameter.
    """

    #: rclpy's executor for this node (``run``); ``_configure`` decides for the plain node.
    executor_kind = 'single'

    def __init__(self, node_name: str = NODE_NAME, *, start: bool = True,
                 **kwargs: Any) -> None:
        super().__init__(node_name, automatically_declare_parameters_from_overrides=True,
                         **kwargs)
        # the node's logger, typed (rclpy leaves Node.get_logger unannotated)
        self.log: RcutilsLogger = self.get_logger()  # type: ignore[no-untyped-call]
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._log_every = LogThrottle(LOG_EVERY)
        # what _activate created (_deactivate destroys)
        self._interfaces: list[Subscription | Publisher | Service | Timer] = []
        self.diagnostics_timer: Timer | None = None
        self._runtime = RuntimeParameters(self, lambda: getattr(self, 'live', None),
                                          lambda: self.diagnostics_timer)
        # a jump back of the ROS clock (a looped bag with use_sim_time): start afresh
        self._jump = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=None, min_backward=Duration(nanoseconds=-1),
                          on_clock_change=False), post_callback=self._clock_jumped)
        if start:
            self._configure()
            self._activate()

    def _configure(self) -> None:
        """Read and validate the parameters (the estimator's keys), build the estimator."""
        problem = node_problem(self, keys=ESTIMATOR_KEYS, runtime=RUNTIME_KEYS,
                               urdf=self._urdf_from_topic)
        self.live = LiveEstimator(problem)
        self.live.now_ns = lambda: self.get_clock().now().nanoseconds  # lag in diagnostics
        s = self.live.settings
        # the events executor cannot deliver message info (array mode needs its stamps)
        kind = str(problem.params['node.executor'])
        self.executor_kind = 'single' if kind == 'events' and s.mode == 'array' else kind
        # 'multi': inputs in one callback group, diagnostics and ~/reset in another, on a
        # two-thread executor; a lock keeps the estimator's state consistent between them
        self._lock = threading.Lock()
        multi = self.executor_kind == 'multi'
        inputs_group = MutuallyExclusiveCallbackGroup() if multi else None
        self._service_group = MutuallyExclusiveCallbackGroup() if multi else None
        self.inputs = InputSubscriptions(self, self.live, inputs_group)
        self.n, self.m = problem.model.n, problem.model.m
        self.labels = list(problem.model.labels)
        self.live.start(time.monotonic())

    def _activate(self) -> None:
        """Subscribe to the input, create the publishers, the service and the timer."""
        s = self.live.settings
        self._subscribe(s.mode, input_qos(s.qos_depth, s.reliability))
        self.outputs = EstimatePublishers(self, self.live, self.labels, s.qos_depth,
                                          self._log_every)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics',
                                                     DIAGNOSTICS_QOS)
        reset_srv = self.create_service(Trigger, '~/reset', self._locked(self.reset_callback),
                                        callback_group=self._service_group)
        # steady clock: diagnostics keep coming while a replayed /clock is paused
        self.diagnostics_timer = self.create_timer(s.diagnostics_period,
                                                   self._locked(self.diagnostics_callback),
                                                   clock=self._steady,
                                                   callback_group=self._service_group)
        self._interfaces = [*self.inputs.subs, *self.outputs.entities, self.diagnostics_pub,
                            reset_srv, self.diagnostics_timer]
        self._fqn = self.get_fully_qualified_name()
        self.log.info(
            f"{s.mode} input on {', '.join(sub.topic_name for sub in self.inputs.subs)} "
            f'({s.reliability}); n={self.n}, m={self.m}, q = [{", ".join(self.labels)}], '
            f'method {self.live.problem.method}, {self.executor_kind} executor')

    def _subscribe(self, mode: str, qos: QoSProfile) -> None:
        """The input subscriptions of ``mode``, raw (bytes that do not deserialise count).

        JointState bytes are read by :func:`~sioc_ros.pipeline.convert.parse_joint_state`,
        which costs a fifth of building the rclpy message (the node's largest cost after
        the middleware's own).
        """
        reader, sub = self.live.reader, self.inputs.subscribe
        if mode == 'joint_states':
            sub(JointState, 'joint_states', self._locked(self.joint_states_callback), qos)
            self._read_pair = (reader.state, reader.control)
        elif mode == 'stamped':
            sub(JointState, 'state', self._locked(self.state_callback), qos)
            sub(JointState, 'control', self._locked(self.control_callback), qos)
            self._read_state, self._read_control = reader.state, reader.control
        else:
            # No stamps: pair in arrival order; the publish (source) time of each sample
            # from the middleware is its stamp for missing-step detection.
            sub(Float64MultiArray, 'state', self._locked(self.state_array_callback), qos)
            sub(Float64MultiArray, 'control', self._locked(self.control_array_callback), qos)

    def _deactivate(self) -> None:
        """Destroy what :meth:`_activate` created (a lifecycle node's deactivate)."""
        destroy_entities(self, self._interfaces)
        self._interfaces, self.diagnostics_timer = [], None
        self.inputs.subs.clear()

    def _urdf_from_topic(self, topic: str) -> str:
        """The URDF text latched on ``topic`` (``system.urdf_topic``); waits for it."""
        return wait_for_string(self, topic, lambda: bool(STOP))

    def _clock_jumped(self, jump: TimeJump) -> None:
        """The ROS clock jumped (a looped bag): :func:`~outputs.clock_jumped`."""
        clock_jumped(self, getattr(self, 'live', None), jump)

    def _locked(self, callback: Callable[..., Any]) -> Callable[..., Any]:
        """``callback`` under the node's lock with the ``multi`` executor, else itself."""
        if self.executor_kind != 'multi':
            return callback
        lock = self._lock

        def locked(*args: Any) -> Any:
            with lock:
                return callback(*args)

        locked.__signature__ = inspect.signature(callback)  # type: ignore[attr-defined]
        return locked

    # ------------------------------------------------------------------ input
    def _rejected(self, kind: str, exc: MessageError) -> None:
        self.live.reject(exc.reason, kind)
        if self._log_every(f'drop.{kind}'):  # kind is the relative topic name
            self.log.warning(f'{self.inputs.topics[kind]}: message dropped ({exc}); '
                                      'counted in diagnostics')

    def state_callback(self, data: bytes) -> None:
        """A stamped state (serialised JointState): convert, pair, estimate."""
        try:
            msg = parse_joint_state(data) or joint_state_view(data)
            x = self._read_state(msg)
        except MessageError as exc:
            self._rejected('state', exc)
            return
        processed = self.live.state(msg.stamp_ns, x)
        if processed:
            self.outputs.publish(processed)

    def control_callback(self, data: bytes) -> None:
        """A stamped control (serialised JointState): convert, pair, estimate."""
        try:
            msg = parse_joint_state(data) or joint_state_view(data)
            u = self._read_control(msg)
        except MessageError as exc:
            self._rejected('control', exc)
            return
        processed = self.live.control(msg.stamp_ns, u)
        if processed:
            self.outputs.publish(processed)

    def joint_states_callback(self, data: bytes) -> None:
        """One ``joint_states`` message: x and u by joint name, a pair by itself."""
        read_x, read_u = self._read_pair
        try:
            msg = parse_joint_state(data) or joint_state_view(data)
            x, u = read_x(msg), read_u(msg)
        except MessageError as exc:
            self._rejected('joint_states', exc)
            return
        self.outputs.publish(self.live.joint_state(msg.stamp_ns, x, u))

    def state_array_callback(self, data: bytes, info: dict[str, Any]) -> None:
        """An array-mode state (its stamp: the middleware's publish time)."""
        try:
            x = vector_from_multiarray(decode(data, Float64MultiArray), self.n, 'state data')
        except MessageError as exc:
            self._rejected('state', exc)
            return
        self.outputs.publish(self.live.state(source_ns(info, self._steady), x))

    def control_array_callback(self, data: bytes, info: dict[str, Any]) -> None:
        """An array-mode control."""
        try:
            u = vector_from_multiarray(decode(data, Float64MultiArray), self.m,
                                       'control data')
        except MessageError as exc:
            self._rejected('control', exc)
            return
        self.outputs.publish(self.live.control(source_ns(info, self._steady), u))

    # ------------------------------------------------------------------ diagnostics, reset
    def diagnostics_callback(self) -> None:
        """Publish the ``input`` and ``estimate`` statuses, named after the node's FQN."""
        if self.live.qos_incompatible:
            self.inputs.recheck_qos()
        self.inputs.check_types()
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        for status in self.live.statuses(time.monotonic(), prefix=self._fqn):
            array.status.append(DiagnosticStatus(
                level=bytes([status.level]), name=status.name, message=status.message,
                hardware_id=self._fqn,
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
        self.log.info(response.message)
        return response


def main(args: Sequence[str] | None = None) -> int:
    """Console script ``estimator`` (``ros2 run sioc_ros estimator --ros-args ...``)."""
    return run(EstimatorNode, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
