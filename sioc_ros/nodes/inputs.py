"""The estimator's input subscriptions: raw bytes in, and the health of their publishers.

Every input subscription is raw (:class:`InputSubscriptions`): a buffer that does not
deserialise is a ``malformed`` message (:func:`decode`), counted and dropped in the
callback, never an exception out of the executor. A publisher whose QoS the
subscription cannot match, or of another message type, never delivers: both are kept
in the :class:`~sioc_ros.pipeline.live.LiveEstimator`'s ``qos_incompatible`` and
``type_incompatible`` (an ERROR in the ``input`` status) until they are gone.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.qos import DurabilityPolicy, QoSPolicyKind, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from sioc_ros.nodes.outputs import check_types
from sioc_ros.pipeline.convert import JointStateView, MessageError, stamp_ns

if TYPE_CHECKING:
    from collections.abc import Callable

    from rclpy.callback_groups import CallbackGroup
    from rclpy.clock import Clock
    from rclpy.event_handler import IncompatibleTypeInfo, QoSRequestedIncompatibleQoSInfo
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from rclpy.subscription import Subscription

    from sioc_ros.pipeline.live import LiveEstimator

__all__ = ['InputSubscriptions', 'decode', 'joint_state_view', 'policy_name', 'source_ns']


class InputSubscriptions:
    """The node's raw input subscriptions, with their incompatible-QoS and type events.

    Parameters
    ----------
    node : Node
        The estimator node (subscribes, asks the graph, logs).
    live : LiveEstimator
        Whose ``qos_incompatible`` and ``type_incompatible`` are kept current.
    group : CallbackGroup, optional
        The inputs' callback group (the ``multi`` executor's).

    Attributes
    ----------
    subs : list of Subscription
        The subscriptions, in their creation order.
    topics : dict
        Relative topic name (as subscribed) → resolved (remapped) name.
    """

    def __init__(self, node: Node, live: LiveEstimator,
                 group: CallbackGroup | None = None) -> None:
        self.node, self.live, self.group = node, live, group
        self.subs: list[Subscription] = []
        self.topics: dict[str, str] = {}
        self._publishers: dict[str, int] = {}  # topic → its publishers when reported

    def subscribe(self, msg_type: Any, topic: str, callback: Callable[..., None],
                  qos: QoSProfile) -> Subscription:
        """A raw subscription whose incompatible-QoS and -type events reach the diagnostics."""
        def on_qos(info: QoSRequestedIncompatibleQoSInfo) -> None:
            self._incompatible_qos(topic, info)

        def on_type(info: IncompatibleTypeInfo) -> None:
            del info
            self.check_types(self.topics.get(topic, topic))

        events = SubscriptionEventCallbacks(incompatible_qos=on_qos, incompatible_type=on_type)
        sub = self.node.create_subscription(
            msg_type, topic, callback, qos, event_callbacks=events, raw=True,
            qos_overriding_options=QoSOverridingOptions.with_default_policies(),
            callback_group=self.group)
        self.subs.append(sub)
        self.topics[topic] = sub.topic_name
        return sub

    def _incompatible_qos(self, topic: str, info: QoSRequestedIncompatibleQoSInfo) -> None:
        """A publisher on ``topic`` offers a QoS our subscription cannot match."""
        policy = policy_name(info.last_policy_kind)
        resolved = self.topics.get(topic, topic)
        self.live.qos_incompatible[resolved] = policy
        self._publishers[resolved] = self.node.count_publishers(resolved)
        self.node.get_logger().error(
            f'{resolved}: a publisher offers an incompatible {policy} QoS, its messages '
            f'never arrive (input.reliability is {self.live.settings.reliability!r}; '
            'best_effort matches every publisher)')

    def check_types(self, only: str | None = None) -> None:
        """Publishers of another type on the inputs: :func:`~outputs.check_types`."""
        check_types(self.node, self.subs, self.live.type_incompatible, only)

    def recheck_qos(self) -> None:
        """Forget an incompatibility once no publisher on the topic still has it."""
        subs = {sub.topic_name: sub for sub in self.subs}
        for topic, policy in list(self.live.qos_incompatible.items()):
            sub = subs.get(topic)
            pubs = self.node.get_publishers_info_by_topic(topic)
            if sub is not None and policy == 'RELIABILITY':
                still = (sub.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                         and any(p.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
                                 for p in pubs))
            elif sub is not None and policy == 'DURABILITY':
                still = (sub.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                         and any(p.qos_profile.durability == DurabilityPolicy.VOLATILE
                                 for p in pubs))
            else:  # other policies: until the publishers that were there are gone
                still = len(pubs) >= self._publishers.get(topic, 1)
            if not still:
                del self.live.qos_incompatible[topic]


def decode(data: bytes, msg_type: Any) -> Any:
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


def joint_state_view(data: bytes) -> JointStateView:
    """The slow path of :func:`~sioc_ros.pipeline.convert.parse_joint_state`: rclpy's."""
    msg = decode(data, JointState)
    return JointStateView(stamp_ns(msg.header), list(msg.name), msg.position, msg.velocity,
                          msg.effort)


def policy_name(kind: Any) -> str:
    """``QoSPolicyKind`` (or its int) as the policy's name, e.g. ``RELIABILITY``."""
    try:
        return QoSPolicyKind(int(getattr(kind, 'value', kind))).name
    except ValueError:
        return str(kind)


def source_ns(info: dict[str, Any] | None, steady: Clock) -> int:
    """Publish time (ns) of an array-mode sample; the steady clock if unavailable."""
    stamp = int(info.get('source_timestamp', 0)) if info else 0
    return stamp if stamp > 0 else steady.now().nanoseconds
