"""QoS of the bag commands: rclpy profiles to and from rosbags', and the recorder's request."""

from __future__ import annotations

from enum import Enum
from typing import TYPE_CHECKING, TypeVar

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from sioc_ros.pipeline.bag import qos_time

if TYPE_CHECKING:
    from rclpy.duration import Duration
    from rclpy.topic_endpoint_info import TopicEndpointInfo
    from rosbags.interfaces import Qos, QosTime

__all__ = ['PLAY_DEPTH', 'RECORD_DEPTH', 'policy_text', 'qos_from_rosbags', 'qos_to_rosbags',
           'serves', 'subscription_qos']

#: Publisher depth used when replaying (only affects how many samples DDS keeps for
#: retransmission; compatible with any subscriber).
PLAY_DEPTH = 100
#: Subscription depth when recording (a burst of this many messages per topic is absorbed
#: while the single-threaded executor writes).
RECORD_DEPTH = 1000

_Enum = TypeVar('_Enum', bound=Enum)


def _time(duration: Duration) -> QosTime:
    """An rclpy Duration as a rosbags QosTime (0 stays "default", huge is infinite)."""
    from rosbags.interfaces import QosTime  # noqa: PLC0415

    ns = int(getattr(duration, 'nanoseconds', 0))
    if ns == 0:
        return QosTime(0, 0)
    value: QosTime = qos_time(ns)
    return value


def _enum(kind: type[_Enum], value: int) -> _Enum:
    """The rclpy policy ``value`` as rosbags' enum ``kind`` (``UNKNOWN`` if it has none)."""
    try:
        return kind(int(value))
    except ValueError:
        return kind['UNKNOWN']


def qos_to_rosbags(profile: QoSProfile) -> Qos:
    """An rclpy profile (e.g. a publisher's offered QoS) as rosbags stores it."""
    from rosbags.interfaces import (  # noqa: PLC0415
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
    )

    return Qos(_enum(QosHistory, profile.history), int(profile.depth),
               _enum(QosReliability, profile.reliability),
               _enum(QosDurability, profile.durability), _time(profile.deadline),
               _time(profile.lifespan), _enum(QosLiveliness, profile.liveliness),
               _time(profile.liveliness_lease_duration),
               bool(profile.avoid_ros_namespace_conventions))


def qos_from_rosbags(offered: list[Qos], depth: int = PLAY_DEPTH) -> QoSProfile:
    """The profile to replay a topic with: its recorded reliability, durability and depth.

    Reliable only if every recorded publisher was reliable, transient-local only if every
    one was (so a late subscriber gets the latched messages, as from the original
    publishers). A transient-local topic keeps the recorded depth (a late subscriber gets
    as many old messages as the original publisher kept); a volatile one keeps
    ``max(depth, recorded depth)`` (only the retransmission buffer).
    """
    from rosbags.interfaces import QosDurability, QosReliability  # noqa: PLC0415

    reliable = all(q.reliability == QosReliability.RELIABLE for q in offered)
    latched = bool(offered) and all(q.durability == QosDurability.TRANSIENT_LOCAL
                                    for q in offered)
    recorded = max((q.depth for q in offered if q.depth > 0), default=0)
    return QoSProfile(
        depth=(recorded or 1) if latched else max(depth, recorded),
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                    else DurabilityPolicy.VOLATILE))


def subscription_qos(infos: list[TopicEndpointInfo]) -> QoSProfile:
    """What ``ros2 bag record`` requests (``Rosbag2QoS::adapt_request_to_offers``).

    Reliable only if every publisher offers reliable, transient-local only if every one
    offers transient-local: a request every publisher can serve.
    """
    reliable = bool(infos) and all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                                   for i in infos)
    latched = bool(infos) and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                                  for i in infos)
    return QoSProfile(
        depth=RECORD_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                    else DurabilityPolicy.VOLATILE))


def serves(request: QoSProfile, wanted: QoSProfile) -> bool:
    """Whether a subscription with ``request`` matches every publisher ``wanted`` serves."""
    return bool((request.reliability == ReliabilityPolicy.BEST_EFFORT
                 or wanted.reliability == ReliabilityPolicy.RELIABLE)
                and (request.durability == DurabilityPolicy.VOLATILE
                     or wanted.durability == DurabilityPolicy.TRANSIENT_LOCAL))


def policy_text(qos: QoSProfile) -> str:
    """``reliable, volatile`` and so on: the two policies the recorder adapts, in words."""
    reliable = qos.reliability == ReliabilityPolicy.RELIABLE
    latched = qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
    return (f"{'reliable' if reliable else 'best effort'}, "
            f"{'transient-local' if latched else 'volatile'}")
