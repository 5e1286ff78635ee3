"""The QoS rules of ``sioc bag record`` / ``play`` (:mod:`sioc_ros.nodes.bag_tools.qos`).

Without DDS: rclpy profiles and rosbags' stored profiles only. Over DDS the same rules are
checked end to end by test_bag_ros2.py (``ros/bag/test_rosbag2_qos_and_clock.py``).
"""

from __future__ import annotations

import itertools

import pytest
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.topic_endpoint_info import TopicEndpointInfo
from rosbags.interfaces import QosDurability, QosReliability, QosTime

from sioc_ros.nodes.bag_tools import (
    PLAY_DEPTH,
    RECORD_DEPTH,
    qos_from_rosbags,
    qos_to_rosbags,
    subscription_qos,
)
from sioc_ros.nodes.bag_tools.qos import policy_text, serves
from sioc_ros.pipeline.bag import INFINITE

BEST, RELIABLE = ReliabilityPolicy.BEST_EFFORT, ReliabilityPolicy.RELIABLE
VOLATILE, LATCHED = DurabilityPolicy.VOLATILE, DurabilityPolicy.TRANSIENT_LOCAL


def profile(reliable: bool = True, latched: bool = False, depth: int = 10) -> QoSProfile:
    return QoSProfile(depth=depth, reliability=RELIABLE if reliable else BEST,
                      durability=LATCHED if latched else VOLATILE)


def publishers(*profiles: QoSProfile) -> list[TopicEndpointInfo]:
    return [TopicEndpointInfo(qos_profile=p) for p in profiles]


def test_an_offered_profile_is_stored_as_rosbag2_stores_it() -> None:
    offered = QoSProfile(depth=7, reliability=BEST, durability=LATCHED,
                         lifespan=Duration(seconds=1.5),
                         deadline=Duration(nanoseconds=2**63 - 1))
    stored = qos_to_rosbags(offered)
    assert stored.depth == 7
    assert stored.reliability == QosReliability.BEST_EFFORT
    assert stored.durability == QosDurability.TRANSIENT_LOCAL
    assert stored.lifespan == QosTime(1, 500_000_000)
    assert stored.deadline == QosTime(*INFINITE)  # rmw's infinite duration
    assert stored.liveliness_lease_duration == QosTime(0, 0)  # 0 stays "default"


@pytest.mark.parametrize(('reliable', 'latched'), list(itertools.product((True, False),
                                                                         repeat=2)))
def test_a_recorded_topic_is_replayed_with_its_policies(reliable: bool, latched: bool) -> None:
    replay = qos_from_rosbags([qos_to_rosbags(profile(reliable, latched, depth=4))])
    assert replay.reliability == (RELIABLE if reliable else BEST)
    assert replay.durability == (LATCHED if latched else VOLATILE)
    # latched: the recorded depth (a late subscriber gets as many old messages);
    # volatile: at least PLAY_DEPTH for the retransmissions
    assert replay.depth == (4 if latched else PLAY_DEPTH)


def test_the_replay_profile_is_one_every_recorded_publisher_could_serve() -> None:
    mixed = [qos_to_rosbags(profile(True, True, 3)), qos_to_rosbags(profile(False, True, 5))]
    replay = qos_from_rosbags(mixed)
    assert (replay.reliability, replay.durability, replay.depth) == (BEST, LATCHED, 5)
    volatile = [qos_to_rosbags(profile(True, False, 300)), qos_to_rosbags(profile(True, True))]
    replay = qos_from_rosbags(volatile)
    assert (replay.reliability, replay.durability, replay.depth) == (RELIABLE, VOLATILE, 300)
    nothing = qos_from_rosbags([])  # a bag without offered_qos_profiles
    assert (nothing.reliability, nothing.durability, nothing.depth) == (RELIABLE, VOLATILE,
                                                                        PLAY_DEPTH)


def test_the_recorder_asks_for_what_every_publisher_offers() -> None:
    both = subscription_qos(publishers(profile(True, True), profile(True, True)))
    assert (both.reliability, both.durability, both.depth) == (RELIABLE, LATCHED, RECORD_DEPTH)
    one_best = subscription_qos(publishers(profile(True, True), profile(False, True)))
    assert (one_best.reliability, one_best.durability) == (BEST, LATCHED)
    one_volatile = subscription_qos(publishers(profile(True, True), profile(True, False)))
    assert (one_volatile.reliability, one_volatile.durability) == (RELIABLE, VOLATILE)
    none = subscription_qos([])
    assert (none.reliability, none.durability) == (BEST, VOLATILE)


@pytest.mark.parametrize(('request_', 'wanted', 'expected'), [
    (profile(False, False), profile(False, False), True),  # best effort, volatile: any
    (profile(False, False), profile(True, True), True),
    (profile(True, False), profile(False, False), False),  # a best-effort publisher
    (profile(True, False), profile(True, False), True),
    (profile(False, True), profile(False, False), False),  # a volatile publisher
    (profile(True, True), profile(True, True), True),
])
def test_a_request_serves_only_if_it_asks_no_more_than_the_new_one(
        request_: QoSProfile, wanted: QoSProfile, expected: bool) -> None:
    assert serves(request_, wanted) is expected


def test_the_policies_in_words() -> None:
    assert policy_text(profile(True, True)) == 'reliable, transient-local'
    assert policy_text(profile(False, False)) == 'best effort, volatile'
