"""``sioc bag record`` and ``sioc bag play``: rosbag2 over live ROS 2 topics, as ``ros2 bag``.

- ``sioc bag record OUT --topics T... [--duration S] [--storage mcap|sqlite3]`` follows
  Jazzy's ``ros2 bag record``: a requested topic is subscribed once a *publisher* of it
  exists (a topic seen only through subscribers waits), *serialized* (``raw=True``: the
  wire bytes are stored unchanged), with the QoS the publishers offer (reliable only if
  every publisher is, transient-local only if every publisher is, so latched messages
  are received). The publishers' offered profiles and type hash go into the metadata
  (``offered_qos_profiles``). A publisher that appears later and cannot be served by
  the current request (best effort, or volatile, under a reliable / transient-local
  request) makes the recorder subscribe again with a request that serves every
  publisher (``ros2 bag record`` only warns and loses its messages). Receive stamps:
  the middleware's receive time; with ``use_sim_time:=true`` the node clock, and topics
  are subscribed only once ``/clock`` has started (as rosbag2). Stops on SIGINT/SIGTERM
  or after ``--duration`` seconds and closes the bag.
- ``sioc bag play BAG [-r R] [--clock [HZ]] [--loop]`` publishes the stored bytes
  unchanged with their original timing scaled by ``R``, with the recorded QoS, and
  ``/clock`` (bag time, :class:`sioc_ros.pipeline.bag.PlayClock`: monotonic, never past
  the next message, within the bag's span) when asked, so a node with
  ``use_sim_time:=true`` runs as if live.

Both take ``--ros-args ...`` last (remaps, ``-p use_sim_time:=true``) and use the ROS
environment as given (``ROS_DOMAIN_ID``, ``ROS_AUTOMATIC_DISCOVERY_RANGE``: source
``scripts/rosenv.sh`` for the project's loopback-only rule). SIGINT and SIGTERM are
caught by the command itself (rclpy's handlers are not installed, so the ROS context
stays valid until the command shuts it down): waiting, playing and recording end at
once, a bag being written is closed and readable, no traceback. Exit 0 on success and
after SIGINT/SIGTERM, 2 on bad input with a one-line ``sioc: error: ...``, and
:data:`WRITE_FAILED` (3) when ``record`` stopped because the bag could not be written (a
full disk): what was written is kept, readable (the message says if ``sioc bag reindex``
is needed). The bag is written as it comes (:mod:`sioc_ros.pipeline.recording`): a
recorder killed with SIGKILL loses at most its last 100 messages or 1 s, and ``sioc bag
reindex`` makes what it wrote readable.
"""

from __future__ import annotations

import contextlib
import importlib
import sys
import time
from typing import TYPE_CHECKING, Any, TextIO

from sioc_ros.nodes.bag_control import PlayerControl, PlayStart
from sioc_ros.nodes.signals import Stop
from sioc_ros.pipeline.bag import (
    BagError,
    BagWriteError,
    BagWriter,
    PlayClock,
    Progress,
    bag_messages,
    list_topics,
    make_progress,
    open_reader,
    qos_time,
)

if TYPE_CHECKING:
    from collections.abc import Callable

    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from rosbags.interfaces import Qos

__all__ = ['WAIT_TIMEOUT', 'WRITE_FAILED', 'Stop', 'message_class', 'play', 'qos_from_rosbags',
           'qos_to_rosbags', 'record', 'subscription_qos']

#: Exit code of ``sioc bag record`` when writing the bag failed (a full disk).
WRITE_FAILED = 3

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
    """The profile to replay a topic with: its recorded reliability, durability and depth.

    Reliable only if every recorded publisher was reliable, transient-local only if every
    one was (so a late subscriber gets the latched messages, as from the original
    publishers). A transient-local topic keeps the recorded depth (a late subscriber gets
    as many old messages as the original publisher kept); a volatile one keeps
    ``max(depth, recorded depth)`` (only the retransmission buffer).
    """
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: PLC0415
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


def subscription_qos(infos: list[Any]) -> QoSProfile:
    """What ``ros2 bag record`` requests (``Rosbag2QoS::adapt_request_to_offers``).

    Reliable only if every publisher offers reliable, transient-local only if every one
    offers transient-local: a request every publisher can serve.
    """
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


def _serves(request: QoSProfile, wanted: QoSProfile) -> bool:
    """Whether a subscription with ``request`` matches every publisher ``wanted`` serves."""
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy  # noqa: PLC0415

    return ((request.reliability == ReliabilityPolicy.BEST_EFFORT
             or wanted.reliability == ReliabilityPolicy.RELIABLE)
            and (request.durability == DurabilityPolicy.VOLATILE
                 or wanted.durability == DurabilityPolicy.TRANSIENT_LOCAL))


def _policy_text(qos: QoSProfile) -> str:
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy  # noqa: PLC0415

    reliable = qos.reliability == ReliabilityPolicy.RELIABLE
    latched = qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
    return (f"{'reliable' if reliable else 'best effort'}, "
            f"{'transient-local' if latched else 'volatile'}")


# --------------------------------------------------------------------------- ROS setup
def _init(ros_args: list[str] | None) -> None:
    import rclpy  # noqa: PLC0415
    from rclpy.signals import SignalHandlerOptions  # noqa: PLC0415

    args = ['sioc', '--ros-args', *ros_args] if ros_args else ['sioc']
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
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
    """Subscribes (raw) to the requested topics once they have publishers; writes what arrives.

    Attributes
    ----------
    pending : dict
        Requested topics (resolved name → as given) not subscribed yet.
    subscriptions : dict
        Topic → ``(subscription, requested QoS)``.
    """

    def __init__(self, node: Node, bag: BagWriter, topics: list[str],
                 select: Callable[[str], bool] | None = None) -> None:
        self.node = node
        self.bag = bag
        self.pending = {node.resolve_topic_name(t): t for t in topics}
        self.select = select  # --all / --regex: topics discovered on the graph
        self._passed: set[str] = set()
        self.subscriptions: dict[str, tuple[Any, QoSProfile]] = {}
        self.types: dict[str, str] = {}
        self.sim_time = bool(node.get_parameter('use_sim_time').value)
        self.total = 0

    def discover(self) -> None:
        """Subscribe to requested topics that now have publishers; adapt to new publishers."""
        if self.sim_time and self.node.get_clock().now().nanoseconds == 0:
            return  # as rosbag2: with sim time, nothing is recorded before /clock starts
        if self.select is not None:
            for name, _ in self.node.get_topic_names_and_types():
                if name in self._passed or name in self.subscriptions:
                    continue
                self._passed.add(name)
                if self.select(name):
                    self.pending.setdefault(name, name)
        for topic in list(self.pending):
            infos = self.node.get_publishers_info_by_topic(topic)
            if infos:
                self._subscribe(topic, infos)
        for topic, (_, request) in list(self.subscriptions.items()):
            infos = [i for i in self.node.get_publishers_info_by_topic(topic)
                     if i.topic_type == self.types[topic]]
            wanted = subscription_qos(infos)
            if infos and not _serves(request, wanted):
                self._listen(topic, wanted)
                _err(f"sioc bag record: a new publisher on '{topic}' needs "
                     f'{_policy_text(wanted)}; subscribed again with that request')

    def _subscribe(self, topic: str, infos: list[Any]) -> None:
        types = list(dict.fromkeys(i.topic_type for i in infos))
        msgtype = types[0]
        if len(types) > 1:
            _err(f"sioc bag record: topic '{topic}' has publishers of several types {types}; "
                 f'recording {msgtype}')
        infos = [i for i in infos if i.topic_type == msgtype]
        del self.pending[topic]
        try:
            message_class(msgtype)
            offered = [qos_to_rosbags(i.qos_profile) for i in infos]
            hashes = {str(i.topic_type_hash) for i in infos
                      if str(i.topic_type_hash).startswith('RIHS01_')}
            rihs01 = hashes.pop() if len(hashes) == 1 else None
            self.bag.add_topic(topic, msgtype, offered, rihs01=rihs01)
        except BagError as exc:
            _err(f'sioc bag record: not recording {topic}: {exc}')
            return
        self.types[topic] = msgtype
        wanted = subscription_qos(infos)
        self._listen(topic, wanted)
        _err(f"sioc bag record: subscribed to '{topic}' [{msgtype}] ({_policy_text(wanted)})")

    def _listen(self, topic: str, qos: QoSProfile) -> None:
        old = self.subscriptions.pop(topic, None)
        if old is not None:
            self.node.destroy_subscription(old[0])
        sub = self.node.create_subscription(message_class(self.types[topic]), topic,
                                            self._callback(topic), qos, raw=True)
        self.subscriptions[topic] = (sub, qos)

    def _callback(self, topic: str) -> Any:
        def on_message(data: bytes, info: dict[str, Any]) -> None:
            if self.sim_time:
                stamp = self.node.get_clock().now().nanoseconds
            else:
                stamp = int(info.get('received_timestamp') or time.time_ns())
            self.bag.write(topic, stamp, data)
            self.total += 1
        return on_message


def record(out: str, topics: list[str], duration: float | None = None,
           storage: str | None = None, ros_args: list[str] | None = None,
           stream: TextIO | None = None,
           select: Callable[[str], bool] | None = None) -> int:
    """Record ``topics`` into the bag ``out`` until SIGINT/SIGTERM or ``duration`` s.

    ``select`` (``--all``, ``--regex``: :func:`sioc_ros.nodes.bag_control.topic_selector`)
    adds every topic seen on the graph that it accepts, once it has a publisher.

    The bag is closed (readable) however the recording ends; a progress counter (count,
    rate; with ``duration`` also the time left) shows on a terminal.
    """
    import rclpy  # noqa: PLC0415
    from rclpy.clock import Clock, ClockType  # noqa: PLC0415

    if duration is not None and not duration > 0.0:
        msg = f'--duration must be positive, got {duration}'
        raise BagError(msg)
    bag = BagWriter(out, storage)  # refuses an existing OUT before ROS starts
    stop = Stop().install()
    node = None
    bar = None
    try:
        _init(ros_args)
        if stop:
            return 0
        bag.open()
        node = rclpy.create_node('sioc_bag_recorder')
        rec = _Recorder(node, bag, topics, select)
        # steady clock: with use_sim_time the ROS clock stands still until /clock arrives
        node.create_timer(0.1, rec.discover, clock=Clock(clock_type=ClockType.STEADY_TIME))
        rec.discover()
        start = time.monotonic()
        end = None if duration is None else start + duration
        # on a terminal: messages so far and their rate; with --duration, the time left
        bar = (Progress(None, stream or sys.stderr, 'recording', 'msgs') if duration is None
               else Progress(max(round(duration), 1), stream or sys.stderr, 'recording', 's'))
        while not stop and (end is None or time.monotonic() < end):
            try:
                rclpy.spin_once(node, timeout_sec=0.05 if end is None
                                else max(0.0, min(0.05, end - time.monotonic())))
                bag.flush_due()  # nothing pending longer than CHUNK_SECONDS
            except BagWriteError:
                break  # a full disk: stop, keep what was written (below)
            if bar.tty and duration is None:
                bar.update(rec.total)
            elif bar.tty:
                bar.note(f'{rec.total} msgs')
                bar.update(min(int(time.monotonic() - start), bar.total or 1))
        bar.close()
        for topic in rec.pending:
            if select is None or topic in topics:
                _err(f"sioc bag record: topic '{topic}' had no publisher; not recorded")
    except BaseException:
        if bar is not None:
            bar.close()
        with contextlib.suppress(BagWriteError):
            bag.close()  # whatever was written stays a readable bag
        _finish(node)
        stop.restore()
        raise
    failed = None
    try:
        bag.close()
    except BagWriteError as exc:
        failed = str(exc)
    _finish(node)
    stop.restore()
    return _summary(bag, out, failed)


def _summary(bag: BagWriter, out: str, failed: str | None) -> int:
    """The last lines of ``record`` and its exit code (:data:`WRITE_FAILED` if ``failed``)."""
    counts = ', '.join(f'{t} {bag.counts[t]}' for t in bag.connections)
    _err(f'sioc bag record: {sum(bag.counts.values())} messages ({counts or "no topics"}) '
         f'-> {out}')
    if failed is not None:
        _err(f'sioc bag record: recording stopped: {failed}')
        return WRITE_FAILED
    return 0


# --------------------------------------------------------------------------- play
def _play_connections(reader: Any, path: str, topics: list[str] | None,
                      with_clock: bool) -> list[Any]:
    """The bag's connections to play: ``topics`` (default all), without its own ``/clock``.

    The bag's ``/clock`` is dropped when ``--clock`` publishes one; a topic the bag lacks
    raises :class:`BagError` naming it.
    """
    present = list_topics(reader)
    wanted = None if not topics else [t if t.startswith('/') else f'/{t}' for t in topics]
    if wanted:
        missing = [t for t in wanted if t not in present]
        if missing:
            have = ', '.join(f'{t} [{typ}]' for t, (typ, _) in sorted(present.items()))
            msg = f"{path}: no topic {', '.join(missing)} in the bag; topics: {have}"
            raise BagError(msg)
    conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
    if with_clock and any(c.topic == '/clock' for c in conns):
        _err("sioc bag play: not replaying the bag's own /clock (--clock publishes it)")
        conns = [c for c in conns if c.topic != '/clock']
    return conns


def play(path: str, rate: float = 1.0, clock: float | None = None, loop: bool = False,
         topics: list[str] | None = None, delay: float = 0.0, wait_for: int = 0,
         ros_args: list[str] | None = None, stream: TextIO | None = None,
         start: PlayStart | None = None) -> int:
    """Publish the messages of a bag with their original timing scaled by ``rate``.

    The player's services (``~/pause``, ``~/resume``, ``~/toggle_paused``,
    ``~/play_next``) and ``start`` (paused; the seconds of the bag every pass skips):
    :mod:`sioc_ros.nodes.bag_control`.

    Parameters
    ----------
    path : str
        Bag file or directory.
    rate : float
        Playback speed factor (2: twice as fast).
    clock : float, optional
        Publish ``/clock`` (``rosgraph_msgs/msg/Clock``, bag time) at this rate (Hz), and
        at each message's own time right before it; see
        :class:`sioc_ros.pipeline.bag.PlayClock` (monotonic within a pass, never past
        the next message, within the bag's span; ``--loop`` jumps back to the start
        for each pass, as ``ros2 bag play --loop`` does).
    loop : bool
        Start over at the end, until SIGINT/SIGTERM.
    topics : list of str, optional
        Play only these topics (default all).
    delay : float
        Seconds to sleep before playing (each loop too, as ``ros2 bag play --delay``).
    wait_for : int
        Before playing, wait (up to :data:`WAIT_TIMEOUT` s) until every topic's publisher
        (``/clock``'s too) is matched with at least this many subscriptions. A volatile
        topic loses what is published before DDS has matched a subscriber, and matching a
        new publisher can take seconds; 0: do not wait.
    stream : TextIO, optional
        Where the progress bar goes (default stderr; a bar on a terminal only).
    """
    import rclpy  # noqa: PLC0415
    from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: PLC0415

    if not rate > 0.0:
        msg = f'--rate must be positive, got {rate}'
        raise BagError(msg)
    if clock is not None and not clock > 0.0:
        msg = f'--clock rate must be positive, got {clock}'
        raise BagError(msg)
    start = start or PlayStart()
    if not 0.0 <= start.offset < float('inf'):
        msg = f'--start-offset must be a non-negative number of seconds, got {start.offset}'
        raise BagError(msg)
    if delay < 0.0 or wait_for < 0:
        msg = f'--delay and --wait-for-subscribers must not be negative, got {delay}, {wait_for}'
        raise BagError(msg)
    stop = Stop().install()
    reader = open_reader(path)
    node = None
    try:
        conns = _play_connections(reader, path, topics, clock is not None)
        classes = {c.msgtype: message_class(c.msgtype) for c in conns}
        _init(ros_args)
        if stop:
            return 0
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
                Clock, '/clock', QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        control = PlayerControl(node, start)
        start_bag = (reader.start_time if reader.message_count else 0) + control.offset_ns
        held = _Held(clock_pub, start_bag, clock)
        _wait_for_subscribers({**pubs, '/clock': clock_pub} if clock_pub else pubs, wait_for,
                              stop, held)
        total = sum(c.msgcount for c in conns)
        count = _play_loop(reader, pubs, rate, clock, clock_pub, loop, delay, stop,
                           make_progress(total, stream or sys.stderr, 'playing'), control)
        # a reliable sample still in flight is lost if the publisher exits at once
        unacked = [t for t, pub in pubs.items() if not _acked(pub, ACK_TIMEOUT, stop)]
        if unacked and not stop:
            _err(f'sioc bag play: not all subscribers acknowledged {", ".join(unacked)} '
                 f'within {ACK_TIMEOUT:g} s')
        _err(f'sioc bag play: published {count} messages from {path}'
             + (' (interrupted)' if stop else ''))
    finally:
        reader.close()
        _finish(node)
        stop.restore()
    return 0


class _Held:
    """``/clock`` held at the bag's start while the player waits (subscribers, ``--delay``).

    A ``use_sim_time`` subscriber (a recorder with sim time waits for ``/clock`` before it
    subscribes, as rosbag2's) sees the clock start before any message.
    """

    def __init__(self, pub: Any, start: int, hz: float | None) -> None:
        self.pub, self.start = pub, int(start)
        self.period = 1.0 / hz if hz else 0.0
        self.next = 0.0

    def __call__(self) -> None:
        now = time.monotonic()
        if self.pub is not None and now >= self.next:
            _publish_clock(self.pub, self.start)
            self.next = now + self.period

    def wait(self, seconds: float, stop: Stop) -> bool:
        """Sleep ``seconds`` holding the clock; ``False`` if a signal came."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self()
            if not stop.sleep(min(0.02, max(0.0, end - time.monotonic()))):
                return False
        return not stop


def _wait_for_subscribers(pubs: dict[str, Any], wanted: int, stop: Stop, held: _Held) -> None:
    """Wait until every publisher has ``wanted`` matched subscriptions (bounded)."""
    held()
    if wanted <= 0:
        return
    end = time.monotonic() + WAIT_TIMEOUT
    short = list(pubs)
    while not stop and time.monotonic() < end:
        short = [t for t, p in pubs.items() if p.get_subscription_count() < wanted]
        if not short:
            return
        held.wait(0.02, stop)
    if not stop:
        _err(f'sioc bag play: after {WAIT_TIMEOUT:g} s, fewer than {wanted} subscribers on '
             f"{', '.join(short)}; playing anyway")


def _acked(pub: Any, timeout: float, stop: Stop) -> bool:
    """Wait for the subscribers' acknowledgements (reliable topics); False on a timeout."""
    from rclpy.duration import Duration  # noqa: PLC0415

    end = time.monotonic() + timeout
    while not stop:
        try:
            if pub.wait_for_all_acked(Duration(nanoseconds=50_000_000)):
                return True
        except Exception:  # noqa: BLE001 - a best-effort publisher: nothing to wait for
            return True
        if time.monotonic() >= end:
            return False
    return True


def _publish_clock(pub: Any, ns: int) -> None:
    from rosgraph_msgs.msg import Clock  # noqa: PLC0415

    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = int(ns // 1_000_000_000), int(ns % 1_000_000_000)
    pub.publish(msg)


class _Ticker:
    """``/clock`` ticks at ``hz`` while the player waits for a message to be due."""

    def __init__(self, pub: Any, hz: float | None) -> None:
        self.pub = pub
        self.period = 1.0 / hz if (hz and pub is not None) else None
        self.next = time.monotonic()

    def wait(self, bag_clock: PlayClock, stamp: int, stop: Stop,
             control: PlayerControl | None = None) -> None:
        """Until the message of bag time ``stamp`` is due (or a signal), ticking.

        While ``control`` is paused the clock stands still and the due times move on
        with the pause; ``play_next`` makes the message due at once.
        """
        while not stop:
            now = time.monotonic()
            if control is not None:
                bag_clock.steady0 += control.take_paused_time()
                if control.paused and control.next_requested:
                    control.next_requested = False
                    bag_clock.steady0 = now - (stamp - bag_clock.start) / 1e9 / bag_clock.rate
                    return
            paused = control is not None and control.paused
            if self.period is not None and now >= self.next:
                value = bag_clock.last if paused else bag_clock.tick(now, stamp)
                _publish_clock(self.pub, value)
                self.next = max(self.next + self.period, now)  # no burst after a stall
            target = float('inf') if paused else bag_clock.due(stamp)
            if now >= target:
                return
            wake = target if self.period is None else min(target, self.next)
            pause = min(0.02, max(0.0, wake - now))
            if control is None:
                time.sleep(pause)
            else:
                control.sleep(pause)  # serves the player's services


def _play_loop(reader: Any, pubs: dict[str, Any], rate: float, clock: float | None,
               clock_pub: Any, loop: bool, delay: float, stop: Stop,
               bar: Progress | None, control: PlayerControl | None = None) -> int:
    """Publish until the end (or forever with ``loop``); returns the messages published.

    Each pass skips the first ``control.offset_ns`` of the bag (``--start-offset``).
    """
    topics = [c.topic for c in reader.connections if c.topic in pubs]
    offset = control.offset_ns if control is not None else 0
    start_bag = (reader.start_time if reader.message_count else 0) + offset
    end_bag = max(reader.end_time - 1, start_bag)  # rosbags' end_time is last + 1
    held = _Held(clock_pub, start_bag, clock)
    count = 0
    first = True
    while not stop:
        held()  # each pass starts at the bag's start (--loop: a jump back, as rosbag2's)
        if delay and not held.wait(delay, stop):
            break
        bag_clock = PlayClock(start_bag, end_bag, rate, time.monotonic())
        ticker = _Ticker(clock_pub, clock)
        done = 0
        for conn, stamp, raw in bag_messages(reader, reader.path, topics):
            if stamp < start_bag:
                continue  # --start-offset
            ticker.wait(bag_clock, stamp, stop, control)
            if stop:
                break
            if clock_pub is not None:
                _publish_clock(clock_pub, bag_clock.reached(stamp))
            pubs[conn.topic].publish(bytes(raw))  # the stored bytes, unchanged
            count += 1
            done += 1
            if first and bar is not None:
                bar.update(done)
        if first and bar is not None:
            bar.update(done, final=True)
        first = False
        if not loop:
            break
    if bar is not None:
        bar.close()
    return count
