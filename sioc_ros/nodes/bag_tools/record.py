"""``sioc bag record``: subscribe to live topics once they have publishers, write the bag.

As Jazzy's ``ros2 bag record`` (the package docstring, :mod:`sioc_ros.nodes.bag_tools`):
raw subscriptions with the QoS the publishers offer, adapted when a new publisher needs
more; the bag written as it comes (:class:`~sioc_ros.pipeline.bag.BagWriter`), closed and
readable however the recording ends.
"""

from __future__ import annotations

import contextlib
import sys
import time
from typing import TYPE_CHECKING, Any, TextIO

from sioc_ros.nodes.bag_tools.qos import policy_text, qos_to_rosbags, serves, subscription_qos
from sioc_ros.nodes.bag_tools.session import err, finish_ros, init_ros, message_class
from sioc_ros.nodes.signals import Stop
from sioc_ros.pipeline.bag import BagError, BagWriteError, BagWriter, Progress

if TYPE_CHECKING:
    from collections.abc import Callable

    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from rclpy.subscription import Subscription
    from rclpy.topic_endpoint_info import TopicEndpointInfo

__all__ = ['WRITE_FAILED', 'Recorder', 'record']

#: Exit code of ``sioc bag record`` when writing the bag failed (a full disk).
WRITE_FAILED = 3


class Recorder:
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
        self.subscriptions: dict[str, tuple[Subscription, QoSProfile]] = {}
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
            if infos and not serves(request, wanted):
                self._listen(topic, wanted)
                err(f"sioc bag record: a new publisher on '{topic}' needs "
                     f'{policy_text(wanted)}; subscribed again with that request')

    def _subscribe(self, topic: str, infos: list[TopicEndpointInfo]) -> None:
        types = list(dict.fromkeys(i.topic_type for i in infos))
        msgtype = types[0]
        if len(types) > 1:
            err(f"sioc bag record: topic '{topic}' has publishers of several types {types}; "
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
            err(f'sioc bag record: not recording {topic}: {exc}')
            return
        self.types[topic] = msgtype
        wanted = subscription_qos(infos)
        self._listen(topic, wanted)
        err(f"sioc bag record: subscribed to '{topic}' [{msgtype}] ({policy_text(wanted)})")

    def _listen(self, topic: str, qos: QoSProfile) -> None:
        old = self.subscriptions.pop(topic, None)
        if old is not None:
            self.node.destroy_subscription(old[0])
        # rclpy's annotation of the callback lacks the (message, message info) form
        sub = self.node.create_subscription(message_class(self.types[topic]), topic,
                                            self._callback(topic),  # type: ignore[arg-type]
                                            qos, raw=True)
        self.subscriptions[topic] = (sub, qos)

    def _callback(self, topic: str) -> Callable[[bytes, dict[str, Any]], None]:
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
    from rclpy.clock import Clock  # noqa: PLC0415
    from rclpy.clock_type import ClockType  # noqa: PLC0415

    if duration is not None and not duration > 0.0:
        msg = f'--duration must be positive, got {duration}'
        raise BagError(msg)
    bag = BagWriter(out, storage)  # refuses an existing OUT before ROS starts
    stop = Stop().install()
    node: Node | None = None
    bar: Progress | None = None
    try:
        init_ros(ros_args)
        if stop:
            return 0
        bag.open()
        node = rclpy.create_node('sioc_bag_recorder')
        rec = Recorder(node, bag, topics, select)
        # steady clock: with use_sim_time the ROS clock stands still until /clock arrives
        node.create_timer(0.1, rec.discover, clock=Clock(clock_type=ClockType.STEADY_TIME))
        rec.discover()
        # on a terminal: messages so far and their rate; with --duration, the time left
        bar = (Progress(None, stream or sys.stderr, 'recording', 'msgs') if duration is None
               else Progress(max(round(duration), 1), stream or sys.stderr, 'recording', 's'))
        _spin(rec, stop, duration, bar)
        bar.close()
        for topic in rec.pending:
            if select is None or topic in topics:
                err(f"sioc bag record: topic '{topic}' had no publisher; not recorded")
    except BaseException:
        if bar is not None:
            bar.close()
        with contextlib.suppress(BagWriteError):
            bag.close()  # whatever was written stays a readable bag
        finish_ros(node)
        stop.release()
        raise
    failed = None
    try:
        bag.close()
    except BagWriteError as exc:
        failed = str(exc)
    finish_ros(node)
    code = _summary(bag, out, failed)
    stop.release()
    return code


def _spin(rec: Recorder, stop: Stop, duration: float | None, bar: Progress) -> None:
    """Write what arrives until a signal, ``duration`` s or a failed write; show progress."""
    import rclpy  # noqa: PLC0415

    start = time.monotonic()
    end = None if duration is None else start + duration
    while not stop and (end is None or time.monotonic() < end):
        try:
            rclpy.spin_once(rec.node, timeout_sec=0.05 if end is None
                            else max(0.0, min(0.05, end - time.monotonic())))
            rec.bag.flush_due()  # nothing pending longer than CHUNK_SECONDS
        except BagWriteError:
            break  # a full disk: stop, keep what was written (record closes the bag)
        if bar.tty and duration is None:
            bar.update(rec.total)
        elif bar.tty:
            bar.note(f'{rec.total} msgs')
            bar.update(min(int(time.monotonic() - start), bar.total or 1))


def _summary(bag: BagWriter, out: str, failed: str | None) -> int:
    """The last lines of ``record`` and its exit code (:data:`WRITE_FAILED` if ``failed``)."""
    counts = ', '.join(f'{t} {bag.counts[t]}' for t in bag.connections)
    err(f'sioc bag record: {sum(bag.counts.values())} messages ({counts or "no topics"}) '
         f'-> {out}')
    if failed is not None:
        err(f'sioc bag record: recording stopped: {failed}')
        return WRITE_FAILED
    return 0

