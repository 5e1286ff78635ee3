"""The state and control messages of a bag, converted as the live node converts them."""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING, Any, NamedTuple, TextIO

import numpy as np

from sioc_ros.pipeline.bag.errors import BagError
from sioc_ros.pipeline.bag.messages import (
    CONTROL_TOPIC,
    JOINT_STATES_TOPIC,
    MODE_TYPES,
    STATE_TOPIC,
)
from sioc_ros.pipeline.bag.progress import make_progress
from sioc_ros.pipeline.bag.reader import bag_messages, list_topics, open_reader
from sioc_ros.pipeline.bag.storage import typestore
from sioc_ros.pipeline.convert import (
    JointStateReader,
    MessageError,
    stamp_ns,
    vector_from_multiarray,
)

if TYPE_CHECKING:
    from collections.abc import Iterator
    from pathlib import Path

    from numpy.typing import NDArray
    from rosbags.interfaces import Connection
    from rosbags.rosbag2 import Reader
    from rosbags.typesys.store import Typestore

    Array = NDArray[np.float64]

__all__ = ['Sample', 'read_samples']


class Sample(NamedTuple):
    """One state or control message of a bag, converted (or why it could not be)."""

    kind: str  # 'state' | 'control'
    stamp: int  # header.stamp (stamped mode) or bag receive time (array mode), ns
    value: Array | None  # None when rejected
    error: MessageError | None


def read_samples(path: str | Path, n: int, m: int, *, state_topic: str | None = None,
                 control_topic: str | None = None, mode: str = 'stamped',
                 velocity: bool = False, progress: bool | None = None,
                 stream: TextIO | None = None,
                 reader: JointStateReader | None = None) -> Iterator[Sample]:
    """The state and control messages of a bag, in bag (receive-time) order, converted.

    Parameters
    ----------
    path : str or Path
        A ``.mcap``/``.db3`` file or a rosbag2 directory (split bags included).
    n, m : int
        State and control dimensions.
    state_topic, control_topic : str, optional
        Default ``/state`` and ``/control``; a relative name is taken from the root.
    mode : {'stamped', 'joint_states', 'array'}
        ``stamped``: ``sensor_msgs/msg/JointState``, x from ``position`` (then
        ``velocity`` when ``velocity``), u from ``effort``, stamp ``header.stamp``.
        ``array``: ``std_msgs/msg/Float64MultiArray``, stamp = the bag's receive time
        (the node uses the publish time; on one machine they differ by microseconds).
        ``joint_states``: one JointState topic (``state_topic``, default
        ``/joint_states``); each message yields one ``joint_states`` sample whose value
        is ``x`` then ``u`` (``n + m`` values).
    reader : JointStateReader, optional
        How JointState messages become x and u (joint names); default by position,
        as ``velocity`` says. :func:`run_bag` passes the live estimator's.
    progress : bool, optional
        Progress bar on ``stream`` (default stderr); ``None``: only for bags of at
        least :data:`PROGRESS_MIN_MESSAGES` messages on the two topics.

    Yields
    ------
    Sample
        A message that fails :mod:`sioc_ros.pipeline.convert`'s checks comes with ``error`` set
        (the node counts and drops those).

    Raises
    ------
    BagError
        Unreadable, truncated or corrupted bag; missing topic (the message lists the
        topics present); wrong message type; an undecodable message.
    """
    if mode not in MODE_TYPES:
        msg = f"input.mode: unknown mode {mode!r}; expected {', '.join(MODE_TYPES)}"
        raise BagError(msg)
    msgtype = MODE_TYPES[mode]
    stream = sys.stderr if stream is None else stream
    joint_states = mode == 'joint_states'
    reader = reader if reader is not None else JointStateReader(n, m, velocity=velocity)
    s_topic, c_topic = _topics(joint_states, state_topic, control_topic)
    store = typestore()
    bag_reader = open_reader(path)
    try:
        s_conns = _connections(bag_reader, path, s_topic, msgtype,
                               'joint_states' if joint_states else 'state', '--state-topic',
                               mode)
        c_conns = [] if joint_states else _connections(
            bag_reader, path, c_topic, msgtype, 'control', '--control-topic', mode)
        total = sum(c.msgcount for c in (*s_conns, *c_conns))
        bar = make_progress(total, stream, 'bag', progress)
        count = 0
        for item in bag_messages(bag_reader, path, list(dict.fromkeys((s_topic, c_topic)))):
            conn = item[0]
            count += 1
            if bar is not None:
                bar.update(count)
            kind = ('joint_states' if joint_states else
                    'state' if conn.topic == s_topic else 'control')
            yield _decode(store, item, count, kind, msgtype, mode, reader, path)
        if bar is not None:
            bar.update(count, final=True)
    finally:
        bag_reader.close()


def _topics(joint_states: bool, state_topic: str | None,
            control_topic: str | None) -> tuple[str, str]:
    """The state and control topics read (one topic, twice, in ``joint_states`` mode)."""
    s_topic = _resolve(state_topic or (JOINT_STATES_TOPIC if joint_states else STATE_TOPIC))
    c_topic = s_topic if joint_states else _resolve(control_topic or CONTROL_TOPIC)
    if s_topic == c_topic and not joint_states:
        msg = f"state and control topics are both '{s_topic}'"
        raise BagError(msg)
    return s_topic, c_topic


def _decode(store: Typestore, item: tuple[Connection, int, bytes], count: int, kind: str,
            msgtype: str, mode: str, reader: JointStateReader, path: str | Path) -> Sample:
    """Message ``count`` of the bag as a :class:`Sample` (``error`` set if malformed)."""
    conn, timestamp, raw = item
    if conn.msgtype != msgtype:  # a storage file disagreeing with metadata.yaml
        msg = (f"{path}: topic '{conn.topic}' has type {conn.msgtype} in a storage "
               f"file; input.mode '{mode}' reads {msgtype}")
        raise BagError(msg)
    try:
        obj = store.deserialize_cdr(bytes(raw), conn.msgtype)
    except Exception as exc:  # noqa: BLE001 - any decoding failure: a malformed message
        # as the node does with a buffer it cannot deserialise: counted, dropped
        error = MessageError('malformed', f"message {count} on '{conn.topic}' is not "
                             f'a valid {conn.msgtype}, corrupted? '
                             f'({type(exc).__name__}: {exc})')
        return Sample(kind, int(timestamp), None, error)
    return _sample(obj, kind, int(timestamp), reader, mode == 'array')


def _sample(obj: Any, kind: str, timestamp: int, reader: JointStateReader,
            array: bool) -> Sample:
    """One deserialised message as a :class:`Sample` (``error`` set if refused)."""
    try:
        if kind == 'joint_states':  # x then u of one message
            value = np.concatenate((reader.state(obj), reader.control(obj)))
        elif not array:
            value = reader.state(obj) if kind == 'state' else reader.control(obj)
        else:
            value = vector_from_multiarray(obj, reader.n if kind == 'state' else reader.m,
                                           f'{kind} data')
    except MessageError as exc:
        return Sample(kind, timestamp, None, exc)
    return Sample(kind, timestamp if array else stamp_ns(obj.header), value, None)


def _topics_text(reader: Reader) -> str:
    topics = list_topics(reader)
    if not topics:
        return 'the bag has no topics'
    return 'topics in the bag: ' + ', '.join(f'{t} [{typ}, {c} msgs]'
                                             for t, (typ, c) in sorted(topics.items()))


def _resolve(name: str) -> str:
    return name if name.startswith('/') else f'/{name}'


def _connections(reader: Reader, path: str | Path, topic: str, msgtype: str, role: str,
                 option: str, mode: str) -> list[Connection]:
    conns = [c for c in reader.connections if c.topic == topic]
    if not conns:
        msg = (f"{path}: no {role} topic '{topic}' (choose one with {option}); "
               f'{_topics_text(reader)}')
        raise BagError(msg)
    wrong = sorted({c.msgtype for c in conns if c.msgtype != msgtype})
    if wrong:
        msg = (f"{path}: topic '{topic}' has type {', '.join(wrong)}; input.mode '{mode}' "
               f'reads {msgtype}')
        raise BagError(msg)
    return conns
