"""``sioc bag play``: publish a bag's stored bytes with their timing, and ``/clock``.

The player's services (pause, resume, play next) are
:class:`~sioc_ros.nodes.bag_control.PlayerControl`; its ``/clock``,
:mod:`sioc_ros.nodes.bag_tools.player_clock`; the package docstring
(:mod:`sioc_ros.nodes.bag_tools`) says what it does as a whole.
"""

from __future__ import annotations

import sys
import time
from typing import TYPE_CHECKING, Any, TextIO

from sioc_ros.nodes.bag_control import PlayerControl, PlayStart
from sioc_ros.nodes.bag_tools.player_clock import HeldClock, Ticker, publish_clock
from sioc_ros.nodes.bag_tools.qos import qos_from_rosbags
from sioc_ros.nodes.bag_tools.session import err, finish_ros, init_ros, message_class
from sioc_ros.nodes.signals import Stop
from sioc_ros.pipeline.bag import (
    BagError,
    PlayClock,
    Progress,
    bag_messages,
    list_topics,
    make_progress,
    open_reader,
)

if TYPE_CHECKING:
    from rclpy.node import Node
    from rclpy.publisher import Publisher
    from rosbags.interfaces import Connection
    from rosbags.rosbag2 import Reader

__all__ = ['ACK_TIMEOUT', 'WAIT_TIMEOUT', 'play']

#: Longest wait (s) at the end for the subscribers to acknowledge the last reliable samples.
ACK_TIMEOUT = 5.0
#: Longest wait for ``--wait-for-subscribers`` (s); playing starts anyway after it.
WAIT_TIMEOUT = 30.0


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

    start = start or PlayStart()
    _check_options(rate, clock, start, delay, wait_for)
    stop = Stop().install()
    reader = open_reader(path)
    node: Node | None = None
    try:
        conns = _play_connections(reader, path, topics, clock is not None)
        classes = {c.msgtype: message_class(c.msgtype) for c in conns}
        init_ros(ros_args)
        if stop:
            return 0
        node = rclpy.create_node('sioc_bag_player')
        pubs = _publishers(node, conns, classes)
        clock_pub = _clock_publisher(node) if clock is not None else None
        control = PlayerControl(node, start)
        start_bag = (reader.start_time if reader.message_count else 0) + control.offset_ns
        held = HeldClock(clock_pub, start_bag, clock)
        _wait_for_subscribers({**pubs, '/clock': clock_pub} if clock_pub else pubs, wait_for,
                              stop, held)
        total = sum(c.msgcount for c in conns)
        count = _play_loop(reader, pubs, rate, clock, clock_pub, loop, delay, stop,
                           make_progress(total, stream or sys.stderr, 'playing'), control)
        # a reliable sample still in flight is lost if the publisher exits at once
        unacked = [t for t, pub in pubs.items() if not _acked(pub, ACK_TIMEOUT, stop)]
        if unacked and not stop:
            err(f'sioc bag play: not all subscribers acknowledged {", ".join(unacked)} '
                f'within {ACK_TIMEOUT:g} s')
        err(f'sioc bag play: published {count} messages from {path}'
            + (' (interrupted)' if stop else ''))
    finally:
        reader.close()
        finish_ros(node)
        stop.release()
    return 0


def _check_options(rate: float, clock: float | None, start: PlayStart, delay: float,
                   wait_for: int) -> None:
    """Refuse a bad ``--rate``, ``--clock``, ``--start-offset``, ``--delay`` or ``--wait-...``."""
    if not rate > 0.0:
        msg = f'--rate must be positive, got {rate}'
        raise BagError(msg)
    if clock is not None and not clock > 0.0:
        msg = f'--clock rate must be positive, got {clock}'
        raise BagError(msg)
    if not 0.0 <= start.offset < float('inf'):
        msg = f'--start-offset must be a non-negative number of seconds, got {start.offset}'
        raise BagError(msg)
    if delay < 0.0 or wait_for < 0:
        msg = f'--delay and --wait-for-subscribers must not be negative, got {delay}, {wait_for}'
        raise BagError(msg)


def _play_connections(reader: Reader, path: str, topics: list[str] | None,
                      with_clock: bool) -> list[Connection]:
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
        err("sioc bag play: not replaying the bag's own /clock (--clock publishes it)")
        conns = [c for c in conns if c.topic != '/clock']
    return conns



def _publishers(node: Node, conns: list[Connection],
                classes: dict[str, Any]) -> dict[str, Publisher]:
    """One publisher per topic of ``conns``, of its class, with its recorded QoS."""
    from rosbags.interfaces import ConnectionExtRosbag2  # noqa: PLC0415

    pubs: dict[str, Publisher] = {}
    for topic in dict.fromkeys(c.topic for c in conns):
        mine = [c for c in conns if c.topic == topic]
        offered = [q for c in mine if isinstance(c.ext, ConnectionExtRosbag2)
                   for q in c.ext.offered_qos_profiles]
        pubs[topic] = node.create_publisher(classes[mine[0].msgtype], topic,
                                            qos_from_rosbags(offered))
    return pubs


def _clock_publisher(node: Node) -> Publisher:
    """``/clock``, as rclpy's TimeSource subscribes to it: depth 1, best effort."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: PLC0415
    from rosgraph_msgs.msg import Clock  # noqa: PLC0415

    return node.create_publisher(
        Clock, '/clock', QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))


def _wait_for_subscribers(pubs: dict[str, Publisher], wanted: int, stop: Stop,
                          held: HeldClock) -> None:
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
        err(f'sioc bag play: after {WAIT_TIMEOUT:g} s, fewer than {wanted} subscribers on '
            f"{', '.join(short)}; playing anyway")


def _acked(pub: Publisher, timeout: float, stop: Stop) -> bool:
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



def _play_loop(reader: Reader, pubs: dict[str, Publisher], rate: float, clock: float | None,
               clock_pub: Publisher | None, loop: bool, delay: float, stop: Stop,
               bar: Progress | None, control: PlayerControl | None = None) -> int:
    """Publish until the end (or forever with ``loop``); returns the messages published.

    Each pass skips the first ``control.offset_ns`` of the bag (``--start-offset``).
    """
    topics = [c.topic for c in reader.connections if c.topic in pubs]
    offset = control.offset_ns if control is not None else 0
    start_bag = (reader.start_time if reader.message_count else 0) + offset
    end_bag = max(reader.end_time - 1, start_bag)  # rosbags' end_time is last + 1
    held = HeldClock(clock_pub, start_bag, clock)
    count = 0
    first = True
    while not stop:
        held()  # each pass starts at the bag's start (--loop: a jump back, as rosbag2's)
        if delay and not held.wait(delay, stop):
            break
        bag_clock = PlayClock(start_bag, end_bag, rate, time.monotonic())
        ticker = Ticker(clock_pub, clock)
        done = 0
        for conn, stamp, raw in bag_messages(reader, str(reader.path), topics):
            if stamp < start_bag:
                continue  # --start-offset
            ticker.wait(bag_clock, stamp, stop, control)
            if stop:
                break
            if clock_pub is not None:
                publish_clock(clock_pub, bag_clock.reached(stamp))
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
