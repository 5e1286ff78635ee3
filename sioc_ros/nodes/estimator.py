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

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import Clock, ClockType, JumpThreshold
from rclpy.duration import Duration
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSPolicyKind, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, UInt32
from std_srvs.srv import Trigger

from sioc_ros.nodes.common import (
    DIAGNOSTICS_QOS,
    LATCHED_QOS,
    STOP,
    covariance_message,
    data_qos,
    input_qos,
    node_problem,
    run,
    weights_message,
)
from sioc_ros.nodes.outputs import (
    check_types,
    clock_jumped,
    destroy_entities,
    estimate_message,
    wait_for_string,
)
from sioc_ros.nodes.runtime import ESTIMATOR_KEYS, RUNTIME_KEYS, RuntimeParameters
from sioc_ros.pipeline.convert import (
    JointStateView,
    MessageError,
    parse_joint_state,
    stamp_ns,
    vector_from_multiarray,
)
from sioc_ros.pipeline.live import LiveEstimator, Processed

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

    from rclpy.clock import TimeJump
    from rclpy.event_handler import QoSRequestedIncompatibleQoSInfo
    from rclpy.subscription import Subscription
    from rclpy.timer import Timer

    from sioc_core.records import Estimate

__all__ = ['LOG_EVERY', 'NODE_NAME', 'EstimatorNode', 'main']

NODE_NAME = 'sioc_estimator'

#: Seconds between two log lines of the same kind (identifications, dropped messages).
LOG_EVERY = 5.0


class EstimatorNode(Node):
    """ROS 2 wrapper of :class:`sioc_ros.pipeline.live.LiveEstimator` (see the module docstring).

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
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._logged: dict[str, float] = {}  # kind → monotonic time of the last log line
        self._qos_publishers: dict[str, int] = {}  # topic → publishers when reported
        self.subs: list[Subscription] = []
        self._topics: dict[str, str] = {}  # relative name → resolved (remapped) name
        self._interfaces: list[Any] = []  # what _activate created (_deactivate destroys)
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
        self._inputs_group = MutuallyExclusiveCallbackGroup() if multi else None
        self._service_group = MutuallyExclusiveCallbackGroup() if multi else None
        self.n, self.m, self.N = problem.model.n, problem.model.m, self.live.N
        self.labels = list(problem.model.labels)
        self.live.start(time.monotonic())

    def _activate(self) -> None:
        """Subscribe to the input, create the publishers, the service and the timer."""
        s = self.live.settings
        qos = input_qos(s.qos_depth, s.reliability)
        reader = self.live.reader
        self.subs = []
        # Every input subscription is raw (a buffer that does not deserialise is counted as
        # malformed in the callback, _decode). JointState bytes are read by parse_joint_state, which
        # costs a fifth of building the rclpy message (the node's largest cost after the
        # middleware's own)
        if s.mode == 'joint_states':
            self.joint_sub = self._subscribe(JointState, 'joint_states',
                                             self.joint_states_callback, qos, raw=True)
            self._read_pair = (reader.state, reader.control)
        elif s.mode == 'stamped':
            self.state_sub = self._subscribe(JointState, 'state', self.state_callback, qos,
                                             raw=True)
            self.control_sub = self._subscribe(JointState, 'control', self.control_callback,
                                               qos, raw=True)
            self._read_state, self._read_control = reader.state, reader.control
        else:
            # No stamps: pair in arrival order; the publish (source) time of each sample
            # from the middleware is its stamp for missing-step detection.
            self.state_sub = self._subscribe(Float64MultiArray, 'state',
                                             self.state_array_callback, qos, raw=True)
            self.control_sub = self._subscribe(Float64MultiArray, 'control',
                                               self.control_array_callback, qos, raw=True)
        # one UInt32 per pair: reliable (serves any subscriber), deep enough for bursts
        self.dim_pub = self.create_publisher(UInt32, '~/intersection_dim',
                                             data_qos(s.qos_depth))
        # the latest estimate, latched for late subscribers
        self.weights_pub = self.create_publisher(Float64MultiArray, '~/weights', LATCHED_QOS)
        # its uncertainty (estimators that give one), latched the same way
        self.std_pub = self.create_publisher(Float64MultiArray, '~/weights_std', LATCHED_QOS)
        self.covariance_pub = self.create_publisher(Float64MultiArray, '~/weights_covariance',
                                                    LATCHED_QOS)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics',
                                                     DIAGNOSTICS_QOS)
        # the latest estimate with its stamp, labels, std, covariance, dim, certificate
        self.estimate_pub = self.create_publisher(DiagnosticArray, '~/estimate', LATCHED_QOS)
        self.reset_srv = self.create_service(Trigger, '~/reset',
                                             self._locked(self.reset_callback),
                                             callback_group=self._service_group)
        # steady clock: diagnostics keep coming while a replayed /clock is paused
        self.diagnostics_timer = self.create_timer(s.diagnostics_period,
                                                   self._locked(self.diagnostics_callback),
                                                   clock=self._steady,
                                                   callback_group=self._service_group)
        self._interfaces = [*self.subs, self.dim_pub, self.weights_pub, self.std_pub,
                            self.covariance_pub, self.diagnostics_pub, self.estimate_pub,
                            self.reset_srv, self.diagnostics_timer]
        self._dim = UInt32()
        self._weights = weights_message([0.0] * len(self.labels), self.labels)  # reused
        self._std = weights_message([0.0] * len(self.labels), self.labels)
        self._covariance = covariance_message(np.zeros((len(self.labels),) * 2), self.labels)
        self._fqn = self.get_fully_qualified_name()
        self.get_logger().info(
            f"{s.mode} input on {', '.join(sub.topic_name for sub in self.subs)} "
            f'({s.reliability}); n={self.n}, m={self.m}, q = [{", ".join(self.labels)}], '
            f'method {self.live.problem.method}, {self.executor_kind} executor')

    def _deactivate(self) -> None:
        """Destroy what :meth:`_activate` created (a lifecycle node's deactivate)."""
        destroy_entities(self, self._interfaces)
        self._interfaces, self.subs, self.diagnostics_timer = [], [], None

    def _urdf_from_topic(self, topic: str) -> str:
        """The URDF text latched on ``topic`` (``system.urdf_topic``); waits for it."""
        return wait_for_string(self, topic, lambda: bool(STOP))

    def _clock_jumped(self, jump: TimeJump) -> None:
        """The ROS clock jumped (a looped bag): :func:`~outputs.clock_jumped`."""
        clock_jumped(self, getattr(self, 'live', None), jump)

    def _subscribe(self, msg_type: Any, topic: str, callback: Callable[..., None],
                   qos: Any, raw: bool = False) -> Subscription:
        """A subscription whose incompatible-QoS events reach the diagnostics."""
        events = SubscriptionEventCallbacks(
            incompatible_qos=lambda info, t=topic: self._incompatible_qos(t, info),
            incompatible_type=lambda _info, t=topic: self._incompatible_type(t))
        sub = self.create_subscription(
            msg_type, topic, self._locked(callback), qos, event_callbacks=events, raw=raw,
            qos_overriding_options=QoSOverridingOptions.with_default_policies(),
            callback_group=self._inputs_group)
        self.subs.append(sub)
        self._topics[topic] = sub.topic_name
        return sub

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
    def _log_every(self, kind: str) -> bool:
        """True at most once per :data:`LOG_EVERY` s for ``kind``.

        rclpy's ``throttle_duration_sec`` inspects the caller's frame on every call (about
        a millisecond), even when it then prints nothing: the hot path throttles first.
        """
        now = time.monotonic()
        if now - self._logged.get(kind, -LOG_EVERY) < LOG_EVERY:
            return False
        self._logged[kind] = now
        return True

    def _rejected(self, kind: str, exc: MessageError) -> None:
        self.live.reject(exc.reason, kind)
        if self._log_every(f'drop.{kind}'):  # kind is the relative topic name
            self.get_logger().warning(f'{self._topics[kind]}: message dropped ({exc}); '
                                      'counted in diagnostics')

    def state_callback(self, data: bytes) -> None:
        """A stamped state (serialised JointState): convert, pair, estimate."""
        try:
            msg = parse_joint_state(data) or _joint_state_view(data)
            x = self._read_state(msg)
        except MessageError as exc:
            self._rejected('state', exc)
            return
        processed = self.live.state(msg.stamp_ns, x)
        if processed:
            self._publish(processed)

    def control_callback(self, data: bytes) -> None:
        """A stamped control (serialised JointState): convert, pair, estimate."""
        try:
            msg = parse_joint_state(data) or _joint_state_view(data)
            u = self._read_control(msg)
        except MessageError as exc:
            self._rejected('control', exc)
            return
        processed = self.live.control(msg.stamp_ns, u)
        if processed:
            self._publish(processed)

    def joint_states_callback(self, data: bytes) -> None:
        """One ``joint_states`` message: x and u by joint name, a pair by itself."""
        read_x, read_u = self._read_pair
        try:
            msg = parse_joint_state(data) or _joint_state_view(data)
            x, u = read_x(msg), read_u(msg)
        except MessageError as exc:
            self._rejected('joint_states', exc)
            return
        self._publish(self.live.joint_state(msg.stamp_ns, x, u))

    def state_array_callback(self, data: bytes, info: dict[str, Any]) -> None:
        """An array-mode state (its stamp: the middleware's publish time)."""
        try:
            x = vector_from_multiarray(_decode(data, Float64MultiArray), self.n, 'state data')
        except MessageError as exc:
            self._rejected('state', exc)
            return
        self._publish(self.live.state(_source_ns(info, self._steady), x))

    def control_array_callback(self, data: bytes, info: dict[str, Any]) -> None:
        """An array-mode control."""
        try:
            u = vector_from_multiarray(_decode(data, Float64MultiArray), self.m,
                                       'control data')
        except MessageError as exc:
            self._rejected('control', exc)
            return
        self._publish(self.live.control(_source_ns(info, self._steady), u))

    def _incompatible_qos(self, topic: str, info: QoSRequestedIncompatibleQoSInfo) -> None:
        """A publisher on ``topic`` offers a QoS our subscription cannot match."""
        policy = _policy_name(info.last_policy_kind)
        resolved = self._topics.get(topic, topic)
        self.live.qos_incompatible[resolved] = policy
        self._qos_publishers[resolved] = self.count_publishers(resolved)
        self.get_logger().error(
            f'{resolved}: a publisher offers an incompatible {policy} QoS, its messages '
            f'never arrive (input.reliability is {self.live.settings.reliability!r}; '
            'best_effort matches every publisher)')

    def _incompatible_type(self, topic: str) -> None:
        """A publisher on ``topic`` has another message type (rmw's incompatible-type event)."""
        self._check_types(self._topics.get(topic, topic))

    def _check_types(self, only: str | None = None) -> None:
        """Publishers of another type on the inputs: :func:`~outputs.check_types`."""
        check_types(self, self.subs, self.live.type_incompatible, only)

    def _recheck_qos(self) -> None:
        """Forget an incompatibility once no publisher on the topic still has it."""
        subs = {sub.topic_name: sub for sub in self.subs}
        for topic, policy in list(self.live.qos_incompatible.items()):
            sub = subs.get(topic)
            pubs = self.get_publishers_info_by_topic(topic)
            if sub is not None and policy == 'RELIABILITY':
                still = (sub.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                         and any(p.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
                                 for p in pubs))
            elif sub is not None and policy == 'DURABILITY':
                still = (sub.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                         and any(p.qos_profile.durability == DurabilityPolicy.VOLATILE
                                 for p in pubs))
            else:  # other policies: until the publishers that were there are gone
                still = len(pubs) >= self._qos_publishers.get(topic, 1)
            if not still:
                del self.live.qos_incompatible[topic]

    # ------------------------------------------------------------------ output
    def _publish(self, processed: list[Processed]) -> None:
        for item in processed:
            est = item.estimate
            dim = est.dim
            self._dim.data = self.N if dim is None else int(dim)  # as live.published_dim
            self.dim_pub.publish(self._dim)
            if est.change is not None:
                self.get_logger().warning(f'step {est.step}: {est.reason}; the weights '
                                          'are estimated afresh')
            if est.identified and est.weights is not None:
                self._publish_estimate(est, item.pair.stamp)

    def _publish_estimate(self, est: Estimate, stamp: int) -> None:
        """``~/weights``, and its std and covariance first when the estimate has them.

        ``~/estimate`` first: all of it in one stamped message (the pair's ``stamp``, ns).
        """
        self.estimate_pub.publish(estimate_message(est, stamp, self.labels, self._fqn,
                                                   self.N))
        if est.std is not None and est.covariance is not None:
            self._std.data = est.std.tolist()
            self._covariance.data = est.covariance.reshape(-1).tolist()
            self.std_pub.publish(self._std)
            self.covariance_pub.publish(self._covariance)
        self._weights.data = est.weights.tolist() if est.weights is not None else []
        self.weights_pub.publish(self._weights)
        self.live.mark_identified(time.monotonic())
        if self._log_every('identified'):
            q = ', '.join(f'{w:.6g}' for w in self._weights.data)
            std = ('' if est.std is None else
                   f' ± [{", ".join(f"{1.96 * s:.2g}" for s in est.std)}] (1.96 std)')
            stats = ''.join(f'{k} {v:.3g}, ' for k, v in (est.stats or {}).items())
            self.get_logger().info(f'identified q = [{q}]{std} ({stats}'
                                   f'{est.steps_in_cycle} steps in cycle)')

    def diagnostics_callback(self) -> None:
        """Publish the ``input`` and ``estimate`` statuses, named after the node's FQN."""
        if self.live.qos_incompatible:
            self._recheck_qos()
        self._check_types()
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
        self.get_logger().info(response.message)
        return response


def _decode(data: bytes, msg_type: Any) -> Any:
    """The message of ``data``; bytes that do not deserialise are a ``malformed`` message.

    Every input subscription is raw so that this runs inside the callback: a
    subscription that deserialises in the executor raises there (``RMWError: failed to
    deserialize ROS message``) and ends the spin, so one bad buffer from any participant
    of the domain would stop the node.
    """
    try:
        return deserialize_message(data, msg_type)
    except Exception as exc:  # noqa: BLE001 - RMWError, MemoryError, ...: the bytes are bad
        name = msg_type.__name__
        raise MessageError('malformed', f'{len(data)} bytes that are not a valid {name} '
                           f'({type(exc).__name__})') from None


def _joint_state_view(data: bytes) -> JointStateView:
    """The slow path of :func:`parse_joint_state`: rclpy deserialises the bytes."""
    msg = _decode(data, JointState)
    return JointStateView(stamp_ns(msg.header), list(msg.name), msg.position, msg.velocity,
                          msg.effort)


def _policy_name(kind: Any) -> str:
    """``QoSPolicyKind`` (or its int) as the policy's name, e.g. ``RELIABILITY``."""
    try:
        return QoSPolicyKind(int(getattr(kind, 'value', kind))).name
    except ValueError:
        return str(kind)


def _source_ns(info: dict[str, Any] | None, steady: Clock) -> int:
    """Publish time (ns) of an array-mode sample; the steady clock if unavailable."""
    stamp = int(info.get('source_timestamp', 0)) if info else 0
    return stamp if stamp > 0 else steady.now().nanoseconds


def main(args: Sequence[str] | None = None) -> int:
    """Console script ``estimator`` (``ros2 run sioc_ros estimator --ros-args ...``)."""
    return run(EstimatorNode, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
