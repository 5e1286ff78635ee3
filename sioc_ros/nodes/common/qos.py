"""The QoS profiles of the nodes: latched estimates, diagnostics, data out, inputs in."""

from __future__ import annotations

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

__all__ = ['DIAGNOSTICS_QOS', 'LATCHED_QOS', 'data_qos', 'input_qos']

#: ``~/weights`` and ``true_weights``: RELIABLE + TRANSIENT_LOCAL, depth 1, so a late
#: subscriber gets the latest estimate (it must ask for TRANSIENT_LOCAL too).
LATCHED_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: ``/diagnostics``: reliable, volatile, KEEP_LAST 10. diagnostic_updater (ros2-jazzy)
#: publishes with depth 1 and takes its period from its parameter
#: ``diagnostic_updater.period``; here the period is ``diagnostics.period`` and the depth
#: 10, so that a subscriber that is briefly slow does not lose a status. Both are
#: reliable and volatile, so every /diagnostics subscriber matches either.
DIAGNOSTICS_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def data_qos(depth: int) -> QoSProfile:
    """Publishers of pairs and ``~/intersection_dim``: RELIABLE, KEEP_LAST ``depth``, volatile.

    A RELIABLE publisher serves both RELIABLE and BEST_EFFORT subscribers, and a
    RELIABLE subscriber gets lost samples retransmitted.
    """
    return QoSProfile(depth=int(depth), history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE)


def input_qos(depth: int, reliability: str = 'best_effort') -> QoSProfile:
    """The estimator's input subscriptions: KEEP_LAST ``depth``, volatile, ``reliability``.

    ``best_effort`` (default, as ``qos_profile_sensor_data`` and robot drivers' joint
    states) matches every publisher: a BEST_EFFORT subscription receives from RELIABLE
    and BEST_EFFORT publishers alike, while a RELIABLE one never matches a BEST_EFFORT
    publisher (no data at all). The price: a sample the network loses is not
    retransmitted; the estimator then sees a missing step and starts a new cycle
    (counted in ``missing_steps``), which on loopback or a wired link is rare.
    ``reliable`` gets retransmissions when every publisher is reliable. rosbag2's
    alternative, adapting to the publishers present at subscription time, misses
    publishers that start later, which is the normal order for a node started first.
    Volatile durability and the default deadline and liveliness match any publisher.
    """
    policy = (ReliabilityPolicy.RELIABLE if reliability == 'reliable'
              else ReliabilityPolicy.BEST_EFFORT)
    return QoSProfile(depth=int(depth), history=HistoryPolicy.KEEP_LAST, reliability=policy,
                      durability=DurabilityPolicy.VOLATILE)
