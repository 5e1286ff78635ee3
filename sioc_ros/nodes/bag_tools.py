"""``sioc bag record`` and ``sioc bag play``: rosbag2 over live ROS 2 topics.

- ``sioc bag record OUT --topics T... [--duration S] [--storage mcap|sqlite3]`` subscribes
  to each topic *serialized* (``raw=True``: the bytes from the wire are stored as they came,
  never deserialised and re-serialised), with the QoS that the publishers offer (as
  ``ros2 bag record`` does: reliable only if every publisher is, transient-local only if
  every publisher is), and writes the offered profiles, full type names, ``cdr`` and the
  receive timestamps (the middleware's receive time; the node clock with
  ``use_sim_time:=true``). A topic that has no publisher yet is subscribed when it
  appears. Stops on SIGINT/SIGTERM or after ``--duration`` seconds and closes the bag.
- ``sioc bag play BAG [--rate R] [--clock [HZ]] [--loop]`` publishes the stored bytes
  unchanged with their original timing scaled by ``R``, with the recorded QoS, and
  ``/clock`` (bag time) when asked, so a node with ``use_sim_time:=true`` runs as if live.

Both take ``--ros-args ...`` last (remaps, ``-p use_sim_time:=true``) and use the ROS
environment as given (``ROS_DOMAIN_ID``, ``ROS_AUTOMATIC_DISCOVERY_RANGE``: source
``scripts/rosenv.sh`` for the project's loopback-only rule). Exit 0 on success and on
SIGINT, 2 on bad input with a one-line ``sioc: error: ...``.
"""

from __future__ import annotations

import importlib
import sys
import time
from typing import TYPE_CHECKING, Any

from sioc_ros.pipeline.bag import (
    BagError,
    BagWriter,
    bag_messages,
    list_topics,
    open_reader,
    qos_time,
)

if TYPE_CHECKING:
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from rosbags.interfaces import Qos

__all__ = ['WAIT_TIMEOUT', 'message_class', 'play', 'qos_from_rosbags', 'qos_to_rosbags',
           'record']

#: Publisher depth used when replaying (only affects how many samples DDS keeps for
#: retransmission; compatible with any subscriber).
PLAY_DEPTH = 100
#: Longest wait (s) at the end for the subscribers to acknowledge the last reliable samples.
ACK_TIMEOUT = 5.0
#: Longest wait for ``--wait-for-subscribers`` (s); playing starts anyway after it.
WAIT_TIMEOUT = 30.0
#: Subscription depth when recording (a burst of this many messages per topic is absorbed
#: while the single-threaded executor writes).
RECORD_DEPTH = 1000


def message_class(msgtype: str) -> Any:
    """The rclpy message class of ``'pkg/msg/Name'`` (importlib; no rosidl_runtime_py)."""
    parts = msgtype.split('/')
    if len(parts) != 3 or not all(parts):
        msg = f"message type {msgtype!r} is not of the form 'package/msg/Name'"
        raise BagError(msg)
    pkg, sub, name = parts
    try:
        return getattr(importlib.import_module(f'{pkg}.{sub}'), name)
    except (ImportError, AttributeError):
        msg = f'message type {msgtype} is not installed (no Python module {pkg}.{sub}.{name})'
        raise BagError(msg) from None


# --------------------------------------------------------------------------- QoS
def _time(duration: Any) -> Any:
    """An rclpy Duration as a rosbags QosTime (0 stays "default", huge is infinite)."""
    from rosbags.interfaces import QosTime  # noqa: PLC0415

    ns = int(getattr(duration, 'nanoseconds', 0))
    return QosTime(0, 0) if ns == 0 else qos_time(ns)


def qos_to_rosbags(profile: QoSProfile) -> Qos:
    """An rclpy profile (e.g. a publisher's offered QoS) as rosbags stores it."""
    from rosbags.interfaces import (  # noqa: PLC0415
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
    )

    def enum(kind: Any, value: Any) -> Any:
        try:
            return kind(int(value))
        except ValueError:
            return kind.UNKNOWN

    return Qos(enum(QosHistory, profile.history), int(profile.depth),
               enum(QosReliability, profile.reliability),
               enum(QosDurability, profile.durability), _time(profile.deadline),
               _time(profile.lifespan), enum(QosLiveliness, profile.liveliness),
               _time(profile.liveliness_lease_duration),
               bool(profile.avoid_ros_namespace_conventions))


def qos_from_rosbags(offered: list[Qos], depth: int = PLAY_DEPTH) -> QoSProfile:
    """The profile to replay a topic with: its recorded reliability and durability.

    Reliable only if every recorded publisher was reliable, transient-local only if every
    one was (as ``ros2 bag play`` adapts); keep-last ``max(depth, recorded depth)``.
    """
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: PLC0415
    from rosbags.interfaces import QosDurability, QosReliability  # noqa: PLC0415

    reliable = all(q.reliability == QosReliability.RELIABLE for q in offered)
    latched = bool(offered) and all(q.durability == QosDurability.TRANSIENT_LOCAL
                                    for q in offered)
    return QoSProfile(
        depth=max([depth, *(q.depth for q in offered)]),
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                    else DurabilityPolicy.VOLATILE))


def _subscription_qos(infos: list[Any]) -> QoSProfile:
    """What ``ros2 bag record`` requests: compatible with every offer."""
    from rclpy.qos import (  # noqa: PLC0415
        DurabilityPolicy,
        QoSProfile,
        ReliabilityPolicy,
    )

    reliable = bool(infos) and all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                                   for i in infos)
    latched = bool(infos) and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                                  for i in infos)
    return QoSProfile(
        depth=RECORD_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                    else DurabilityPolicy.VOLATILE))


# --------------------------------------------------------------------------- ROS setup
def _init(ros_args: list[str] | None) -> None:
    import rclpy  # noqa: PLC0415

    args = ['sioc', '--ros-args', *ros_args] if ros_args else ['sioc']
    try:
        rclpy.init(args=args)
    except Exception as exc:  # noqa: BLE001 - rcl reports bad --ros-args as RuntimeError etc.
        msg = f'cannot start ROS: {exc}'
        raise BagError(msg) from None


def _finish(node: Node | None) -> None:
    import rclpy  # noqa: PLC0415

    if node is not None:
        node.destroy_node()
    rclpy.try_shutdown()


def _err(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


# --------------------------------------------------------------------------- record
class _Recorder:
    """Subscribes (raw) to topics as they appear and writes what arrives."""

    def __init__(self, node: Node, bag: BagWriter, topics: list[str]) -> None:
        self.node = node
        self.bag = bag
        self.pending = {node.resolve_topic_name(t): t for t in topics}
        self.subscriptions: dict[str, Any] = {}
        self.failed: dict[str, str] = {}
        self.sim_time = bool(node.get_parameter('use_sim_time').value)

    def discover(self) -> None:
        """Subscribe to every pending topic that now has a type on the graph."""
        if not self.pending:
            return
        graph = dict(self.node.get_topic_names_and_types())
        for topic in list(self.pending):
            types = graph.get(topic)
            if not types:
                continue
            del self.pending[topic]
            msgtype = types[0]
            if len(types) > 1:
                _err(f"sioc bag record: topic '{topic}' has several types {types}; "
                     f'recording {msgtype}')
            try:
                cls = message_class(msgtype)
                infos = [i for i in self.node.get_publishers_info_by_topic(topic)
                         if i.topic_type == msgtype]
                offered = [qos_to_rosbags(i.qos_profile) for i in infos]
                rihs01 = next((str(i.topic_type_hash) for i in infos
                               if str(i.topic_type_hash).startswith('RIHS01_')), None)
                self.bag.add_topic(topic, msgtype, offered, rihs01=rihs01)
            except BagError as exc:
                self.failed[topic] = str(exc)
                _err(f'sioc bag record: not recording {topic}: {exc}')
                continue
            self.subscriptions[topic] = self.node.create_subscription(
                cls, topic, self._callback(topic), _subscription_qos(infos), raw=True)
            _err(f"sioc bag record: subscribed to '{topic}' [{msgtype}]")

    def _callback(self, topic: str) -> Any:
        def on_message(data: bytes, info: dict[str, Any]) -> None:
            if self.sim_time:
                stamp = self.node.get_clock().now().nanoseconds
            else:
                stamp = int(info.get('received_timestamp') or time.time_ns())
            self.bag.write(topic, stamp, data)
        return on_message


def record(out: str, topics: list[str], duration: float | None = None,
           storage: str | None = None, ros_args: list[str] | None = None) -> int:
    """Record ``topics`` into the bag ``out`` until SIGINT/SIGTERM or ``duration`` s."""
    import rclpy  # noqa: PLC0415
    from rclpy.clock import Clock, ClockType  # noqa: PLC0415
    from rclpy.executors import ExternalShutdownException  # noqa: PLC0415

    if duration is not None and not duration > 0.0:
        msg = f'--duration must be positive, got {duration}'
        raise BagError(msg)
    bag = BagWriter(out, storage)  # refuses an existing OUT before ROS starts
    _init(ros_args)
    node = None
    bag.open()
    try:
        node = rclpy.create_node('sioc_bag_recorder')
        rec = _Recorder(node, bag, topics)
        # steady clock: with use_sim_time the ROS clock stands still until /clock arrives
        node.create_timer(0.1, rec.discover, clock=Clock(clock_type=ClockType.STEADY_TIME))
        rec.discover()
        end = None if duration is None else time.monotonic() + duration
        try:
            while rclpy.ok() and (end is None or time.monotonic() < end):
                rclpy.spin_once(node, timeout_sec=0.05 if end is None
                                else max(0.0, min(0.05, end - time.monotonic())))
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        for topic in rec.pending:
            _err(f"sioc bag record: topic '{topic}' never appeared; not recorded")
    except BaseException:
        bag.abort()
        _finish(node)
        raise
    bag.close()
    _finish(node)
    counts = ', '.join(f'{t} {bag.counts[t]}' for t in bag.connections)
    _err(f'sioc bag record: {sum(bag.counts.values())} messages ({counts or "no topics"}) '
         f'-> {out}')
    return 0


# --------------------------------------------------------------------------- play
def play(path: str, rate: float = 1.0, clock: float | None = None, loop: bool = False,
         topics: list[str] | None = None, delay: float = 0.0, wait_for: int = 0,
         ros_args: list[str] | None = None) -> int:
    """Publish the messages of a bag with their original timing scaled by ``rate``.

    Parameters
    ----------
    path : str
        Bag file or directory.
    rate : float
        Playback speed factor (2: twice as fast).
    clock : float, optional
        Publish ``/clock`` (``rosgraph_msgs/msg/Clock``, bag time) at this rate (Hz), and
        at each message's own time right before it.
    loop : bool
        Start over at the end, until SIGINT.
    topics : list of str, optional
        Play only these topics (default all).
    delay : float
        Seconds to sleep before playing (each loop too, as ``ros2 bag play --delay``).
    wait_for : int
        Before playing, wait (up to :data:`WAIT_TIMEOUT` s) until every topic's publisher
        (``/clock``'s too) is matched with at least this many subscriptions. A volatile
        topic loses what is published before DDS has matched a subscriber, and matching a
        new publisher can take seconds; 0: do not wait.
    """
    import rclpy  # noqa: PLC0415
    from rclpy.executors import ExternalShutdownException  # noqa: PLC0415
    from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: PLC0415

    if not rate > 0.0:
        msg = f'--rate must be positive, got {rate}'
        raise BagError(msg)
    if clock is not None and not clock > 0.0:
        msg = f'--clock rate must be positive, got {clock}'
        raise BagError(msg)
    if delay < 0.0 or wait_for < 0:
        msg = f'--delay and --wait-for-subscribers must not be negative, got {delay}, {wait_for}'
        raise BagError(msg)
    reader = open_reader(path)
    try:
        present = list_topics(reader)
        wanted = None if not topics else [t if t.startswith('/') else f'/{t}' for t in topics]
        if wanted:
            missing = [t for t in wanted if t not in present]
            if missing:
                have = ', '.join(f'{t} [{typ}]' for t, (typ, _) in sorted(present.items()))
                msg = f"{path}: no topic {', '.join(missing)} in the bag; topics: {have}"
                raise BagError(msg)
        conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
        if clock is not None and any(c.topic == '/clock' for c in conns):
            _err("sioc bag play: not replaying the bag's own /clock (--clock publishes it)")
            conns = [c for c in conns if c.topic != '/clock']
        classes = {c.msgtype: message_class(c.msgtype) for c in conns}
        _init(ros_args)
        node = None
        try:
            node = rclpy.create_node('sioc_bag_player')
            pubs: dict[str, Any] = {}
            for topic in dict.fromkeys(c.topic for c in conns):
                mine = [c for c in conns if c.topic == topic]
                offered = [q for c in mine for q in c.ext.offered_qos_profiles]
                pubs[topic] = node.create_publisher(classes[mine[0].msgtype], topic,
                                                    qos_from_rosbags(offered))
            clock_pub = None
            if clock is not None:
                from rosgraph_msgs.msg import Clock  # noqa: PLC0415

                # what rclpy's TimeSource subscribes with: depth 1, best effort
                clock_pub = node.create_publisher(
                    Clock, '/clock', QoSProfile(depth=1,
                                                reliability=ReliabilityPolicy.BEST_EFFORT))
            _wait_for_subscribers({**pubs, '/clock': clock_pub} if clock_pub else pubs, wait_for)
            count = _play_loop(reader, pubs, rate, clock, clock_pub, loop, delay)
            # a reliable sample still in flight is lost if the publisher exits at once
            unacked = [t for t, pub in pubs.items() if not _acked(pub, ACK_TIMEOUT)]
            if unacked:
                _err(f'sioc bag play: not all subscribers acknowledged {", ".join(unacked)} '
                     f'within {ACK_TIMEOUT:g} s')
            _err(f'sioc bag play: published {count} messages from {path}')
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            _finish(node)
    finally:
        reader.close()
    return 0


def _wait_for_subscribers(pubs: dict[str, Any], wanted: int) -> None:
    """Wait until every publisher has ``wanted`` matched subscriptions (bounded)."""
    import rclpy  # noqa: PLC0415

    if wanted <= 0:
        return
    end = time.monotonic() + WAIT_TIMEOUT
    while rclpy.ok() and time.monotonic() < end:
        short = [t for t, p in pubs.items() if p.get_subscription_count() < wanted]
        if not short:
            return
        time.sleep(0.02)
    if rclpy.ok():
        _err(f'sioc bag play: after {WAIT_TIMEOUT:g} s, fewer than {wanted} subscribers on '
             f"{', '.join(short)}; playing anyway")


def _acked(pub: Any, timeout: float) -> bool:
    """Wait for the subscribers' acknowledgements (reliable topics); False on a timeout."""
    import rclpy  # noqa: PLC0415
    from rclpy.duration import Duration  # noqa: PLC0415

    if not rclpy.ok():
        return True  # interrupted: nothing to wait for
    try:
        return bool(pub.wait_for_all_acked(Duration(seconds=timeout)))
    except Exception:  # noqa: BLE001 - RCLError when the context ends meanwhile (SIGINT)
        return True


def _publish_clock(pub: Any, ns: int) -> None:
    from rosgraph_msgs.msg import Clock  # noqa: PLC0415

    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = int(ns // 1_000_000_000), int(ns % 1_000_000_000)
    pub.publish(msg)


def _play_loop(reader: Any, pubs: dict[str, Any], rate: float, clock: float | None,
               clock_pub: Any, loop: bool, delay: float) -> int:
    """Publish until the end (or forever with ``loop``); returns the messages published."""
    import rclpy  # noqa: PLC0415

    start_bag = reader.start_time if reader.message_count else 0
    tick = 1.0 / clock if clock else None
    if clock_pub is not None:
        _publish_clock(clock_pub, start_bag)
    count = 0
    while rclpy.ok():
        deadline = time.monotonic() + delay
        while rclpy.ok() and time.monotonic() < deadline:
            time.sleep(min(0.02, max(0.0, deadline - time.monotonic())))
        wall0 = time.monotonic()
        next_tick = wall0
        for conn, stamp, raw in bag_messages(reader, reader.path, list(pubs)):
            # wall time of this message: its bag time since the start, scaled by 1/rate
            target = wall0 + (stamp - start_bag) / 1e9 / rate
            while rclpy.ok():
                now = time.monotonic()
                if clock_pub is not None and tick is not None and now >= next_tick:
                    _publish_clock(clock_pub, start_bag + int((now - wall0) * rate * 1e9))
                    next_tick += tick
                if now >= target:
                    break
                wake = target if tick is None else min(target, next_tick)
                time.sleep(min(0.05, max(0.0, wake - now)))
            if not rclpy.ok():
                break
            if clock_pub is not None:
                _publish_clock(clock_pub, stamp)  # sim time reaches the message's own time
            pubs[conn.topic].publish(bytes(raw))  # the stored bytes, unchanged
            count += 1
        if not loop:
            break
    return count
