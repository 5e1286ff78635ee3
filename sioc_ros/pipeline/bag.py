"""rosbag2 I/O through ``rosbags``: write trajectories, read pairs, estimate offline.

All bag reading and writing of the project lives here (``sioc bag record/play`` in
:mod:`sioc_ros.nodes.bag_tools` use these helpers too). No rosbag2 C++ and no rclpy: this module
works on a machine without ROS.

Bag layout written and read by default (the estimator node's inputs at the root
namespace):

- ``/state`` — ``sensor_msgs/msg/JointState``, the state ``x_k`` in ``position``
  (names ``x1 … xn``), ``header.stamp`` = time of step k;
- ``/control`` — ``sensor_msgs/msg/JointState``, the control ``u_k`` in ``effort``
  (names ``u1 … um``), the same stamp as its state.

A path ending in ``.mcap`` or ``.db3`` is one storage file (rosbag2 keeps its metadata
inside the file; ``ros2 bag info/play FILE`` opens it); any other path is a rosbag2
directory with ``metadata.yaml`` (what ``ros2 bag record -o DIR`` writes). Metadata is
rosbag2 version 9 (what Jazzy writes): ``cdr`` serialisation, full type names, QoS
profiles with string enums, message definitions and type hashes.

Offline estimation (:func:`estimate_bag`) feeds the messages, in the bag's
(receive-time) order, to :class:`sioc_ros.pipeline.live.LiveEstimator`, the very object the live
node runs: the same message checks (:mod:`sioc_ros.pipeline.convert`), the same pairing
(:class:`sioc_core.pairing.StampPairer` on ``header.stamp`` in ``input.mode: stamped``,
arrival order with ``std_msgs/msg/Float64MultiArray`` in ``array`` mode), the same
missing-step decisions (:class:`sioc_core.pairing.StepClock`) and counters.
"""

from __future__ import annotations

import re
import shutil
import sqlite3
import sys
import time
from collections import Counter
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple, TextIO

import numpy as np

from sioc_core.errors import SiocError
from sioc_ros.pipeline.convert import (
    JointStateReader,
    MessageError,
    stamp_ns,
    vector_from_multiarray,
)
from sioc_ros.pipeline.live import LiveEstimator, Processed

if TYPE_CHECKING:
    from collections.abc import Iterator, Sequence
    from types import TracebackType

    from numpy.typing import NDArray
    from rosbags.interfaces import Connection, Qos
    from rosbags.rosbag2 import Reader
    from rosbags.typesys.store import Typestore

    from sioc_core.base import OnlineEstimator
    from sioc_core.problem import Problem
    from sioc_core.records import Estimate
    from sioc_ros.pipeline.recording import InPlaceWriter

    Array = NDArray[np.float64]

__all__ = [
    'CONTROL_TOPIC',
    'JOINT_STATE',
    'MULTIARRAY',
    'STATE_TOPIC',
    'BagError',
    'BagLayout',
    'BagWriteError',
    'BagWriter',
    'PlayClock',
    'Progress',
    'Sample',
    'bag_info',
    'bag_messages',
    'default_qos',
    'estimate_bag',
    'joint_state_cdr',
    'list_topics',
    'make_progress',
    'multiarray_cdr',
    'open_reader',
    'qos_text',
    'qos_time',
    'read_error',
    'read_samples',
    'run_bag',
    'storage_of',
    'typestore',
    'write_trajectory',
]

#: Default topics (the estimator node's ``state``/``control`` at the root namespace).
STATE_TOPIC = '/state'
CONTROL_TOPIC = '/control'
JOINT_STATE = 'sensor_msgs/msg/JointState'
MULTIARRAY = 'std_msgs/msg/Float64MultiArray'
#: Message types each ``input.mode`` reads.
MODE_TYPES = {'stamped': JOINT_STATE, 'joint_states': JOINT_STATE, 'array': MULTIARRAY}
#: The one topic of ``input.mode: joint_states`` (``state_topic`` chooses another).
JOINT_STATES_TOPIC = '/joint_states'
#: rosbag2 metadata version written (Jazzy's rosbag2 0.26 writes 9).
VERSION = 9
#: First stamp of :func:`write_trajectory` unless given: 2023-11-14T22:13:20Z, fixed so
#: that the same trajectory gives the same bag.
DEFAULT_START_NS = 1_700_000_000 * 1_000_000_000
#: ``RMW_DURATION_INFINITE`` as rosbag2 stores it (sec, nsec).
INFINITE = (9_223_372_036, 854_775_807)
#: Bags with at least this many messages show a progress bar by default.
PROGRESS_MIN_MESSAGES = 10_000


class BagError(SiocError):
    """A bag cannot be read or written, or does not hold what the problem needs."""


# --------------------------------------------------------------------------- common
@lru_cache(maxsize=1)
def typestore() -> Typestore:
    """The ROS 2 Jazzy type store of ``rosbags`` (message classes, definitions, hashes)."""
    from rosbags.typesys import Stores, get_typestore  # noqa: PLC0415

    return get_typestore(Stores.ROS2_JAZZY)


def storage_of(path: str | Path, storage: str | None = None) -> tuple[str, bool]:
    """Storage plugin for ``path`` and whether it is a single storage file.

    ``.mcap`` / ``.db3`` name one file of that storage; anything else a rosbag2 directory
    of ``storage`` (``'mcap'``, Jazzy's default, or ``'sqlite3'``).
    """
    suffix = Path(path).suffix
    if suffix in ('.mcap', '.db3'):
        kind = 'mcap' if suffix == '.mcap' else 'sqlite3'
        if storage is not None and storage != kind:
            msg = f'{path}: the name says {kind} but storage {storage!r} was asked'
            raise BagError(msg)
        return kind, True
    kind = storage or 'mcap'
    if kind not in ('mcap', 'sqlite3'):
        msg = f"unknown storage {kind!r}; expected 'mcap' or 'sqlite3'"
        raise BagError(msg)
    return kind, False


def qos_time(ns: int | None) -> Any:
    """``ns`` nanoseconds as a rosbags ``QosTime``; ``None`` or beyond int64: infinite."""
    from rosbags.interfaces import QosTime  # noqa: PLC0415

    if ns is None or ns >= 9_223_372_036_854_775_807:
        return QosTime(*INFINITE)
    return QosTime(int(ns) // 1_000_000_000, int(ns) % 1_000_000_000)


def default_qos(depth: int = 10, reliable: bool = True, transient_local: bool = False) -> Qos:
    """The profile a ``rclpy`` publisher of ``depth`` offers, as rosbag2 stores it.

    Keep-last ``depth``, reliable (or best effort), volatile (or transient-local),
    infinite deadline, lifespan and lease, automatic liveliness.
    """
    from rosbags.interfaces import (  # noqa: PLC0415
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
    )

    return Qos(QosHistory.KEEP_LAST, int(depth),
               QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
               QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
               qos_time(None), qos_time(None), QosLiveliness.AUTOMATIC, qos_time(None),
               False)


# --------------------------------------------------------------------------- writing
class BagWriter:
    """A rosbag2 writer (context manager) for one file or one directory.

    Parameters
    ----------
    path : str or Path
        ``*.mcap`` / ``*.db3``: one storage file; otherwise a rosbag2 directory.
        Must not exist (bags are never overwritten).
    storage : {'mcap', 'sqlite3'}, optional
        Storage of a directory bag (default ``mcap``); a file's suffix decides for it.

    Notes
    -----
    The bag is written where asked, as it goes (:mod:`sioc_ros.pipeline.recording`):
    MCAP in chunks of at most ``CHUNK_MESSAGES`` messages or ``CHUNK_SECONDS`` s flushed
    to the file, sqlite3 in WAL mode committed as often. A process killed while writing
    leaves a bag that ``sioc bag reindex`` (:func:`~sioc_ros.pipeline.recording.recover`)
    makes readable; a failed write (a full disk) raises :class:`BagWriteError`, and
    :meth:`close` then keeps what was written.
    """

    def __init__(self, path: str | Path, storage: str | None = None) -> None:
        self.path = Path(path)
        self.storage, self.single = storage_of(self.path, storage)
        if self.path.exists():
            msg = f'{self.path} exists already; bags are never overwritten'
            raise BagError(msg)
        self._writer: InPlaceWriter | None = None
        self.failed: str | None = None  # why writing stopped (a full disk), if it did
        self.connections: dict[str, Connection] = {}
        self.counts: Counter[str] = Counter()

    def open(self) -> BagWriter:
        """Create the bag; returns ``self``."""
        from rosbags.rosbag2 import StoragePlugin, WriterError  # noqa: PLC0415

        from sioc_ros.pipeline.recording import InPlaceWriter  # noqa: PLC0415

        plugin = StoragePlugin.MCAP if self.storage == 'mcap' else StoragePlugin.SQLITE3
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = InPlaceWriter(self.path, plugin, self.single, VERSION)
            self._writer.open()
        except (OSError, WriterError, sqlite3.Error) as exc:
            self._writer = None
            msg = f'{self.path}: cannot create the bag ({exc})'
            raise BagError(msg) from None
        return self

    def add_topic(self, topic: str, msgtype: str, qos: Sequence[Qos] | None = None,
                  msgdef: str | None = None, rihs01: str | None = None) -> Connection:
        """Declare ``topic`` of ``msgtype`` (e.g. ``'sensor_msgs/msg/JointState'``).

        The message definition and type hash come from the Jazzy type store, or from
        ``msgdef``/``rihs01`` for a type the store lacks. ``qos`` are the offered
        profiles stored in the metadata (default: one :func:`default_qos`).
        """
        writer = self._open_writer()
        store = typestore()
        known = msgtype in store.types
        if not known and not rihs01:
            msg = (f"topic '{topic}': type {msgtype!r} is not in the Jazzy type store and the "
                   'publisher reported no type hash')
            raise BagError(msg)
        try:
            conn = writer.add_connection(
                topic, msgtype, typestore=store if known and msgdef is None else None,
                msgdef=None if known and msgdef is None else (msgdef or ''),
                rihs01=None if known and msgdef is None else rihs01,
                serialization_format='cdr',
                offered_qos_profiles=list(qos) if qos is not None else [default_qos()])
        except (OSError, sqlite3.Error) as exc:
            raise self._failure(exc) from None
        self.connections[topic] = conn
        return conn

    def write(self, topic: str, timestamp: int, data: bytes | memoryview) -> None:
        """Write one serialised (CDR) message of ``topic`` received at ``timestamp`` (ns).

        Raises :class:`BagWriteError` when the storage refuses it (a full disk); every
        message written before stays in the bag.
        """
        writer = self._open_writer()
        try:
            writer.write(self.connections[topic], int(timestamp), data)
        except (OSError, sqlite3.Error) as exc:
            raise self._failure(exc) from None
        self.counts[topic] += 1

    def flush_due(self) -> None:
        """Flush pending messages older than ``CHUNK_SECONDS`` (call it when idle)."""
        if self._writer is not None and self.failed is None:
            try:
                self._writer.flush_due()
            except (OSError, sqlite3.Error) as exc:
                raise self._failure(exc) from None

    def _open_writer(self) -> InPlaceWriter:
        if self._writer is None:
            msg = 'the bag is not open'
            raise BagError(msg)
        if self.failed is not None:
            raise BagWriteError(self.failed)
        return self._writer

    def _failure(self, exc: BaseException) -> BagWriteError:
        text = (exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc))
        self.failed = f'{self.path}: writing failed ({text})'
        return BagWriteError(self.failed)

    def close(self) -> None:
        """Finish the bag (index, metadata); after a failed write, keep what was written.

        Raises :class:`BagWriteError` if the bag could not be finished; it then says
        whether ``sioc bag reindex`` made it readable.
        """
        writer, self._writer = self._writer, None
        if writer is None:
            return
        if self.failed is None:
            try:
                writer.close()
            except (OSError, sqlite3.Error) as exc:
                self._failure(exc)
            else:
                return
        from sioc_ros.pipeline.recording import recover  # noqa: PLC0415

        writer.release_reserve()  # room to finish the bag
        writer.abort_storage()
        try:
            done = recover(self.path)
        except (OSError, sqlite3.Error, SiocError) as exc:
            msg = (f'{self.failed}; the bag is not finished ({exc}): free some space and run '
                   f'sioc bag reindex {self.path}')
            raise BagWriteError(msg) from None
        msg = f'{self.failed}; kept what was written ({done})'
        raise BagWriteError(msg)

    def abort(self) -> None:
        """Drop the bag being written: nothing is left under its name."""
        writer, self._writer = self._writer, None
        if writer is None:
            return
        writer.abort_storage()
        writer.release_reserve()
        if self.path.is_dir():
            shutil.rmtree(self.path, ignore_errors=True)
        else:
            for extra in ('', '-wal', '-shm', '-journal'):
                self.path.with_name(self.path.name + extra).unlink(missing_ok=True)

    def __enter__(self) -> BagWriter:
        return self.open()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


class BagWriteError(BagError):
    """Writing a bag failed (a full disk); what was written before is kept."""


def _time(ns: int) -> Any:
    store = typestore()
    return store.types['builtin_interfaces/msg/Time'](sec=int(ns // 1_000_000_000),
                                                      nanosec=int(ns % 1_000_000_000))


def joint_state_cdr(stamp: int, names: Sequence[str], position: Array | None = None,
                    effort: Array | None = None, frame_id: str = '') -> bytes:
    """A ``sensor_msgs/msg/JointState`` serialised as CDR (what rosbag2 stores)."""
    store = typestore()
    empty = np.zeros(0, dtype=np.float64)
    msg = store.types[JOINT_STATE](
        header=store.types['std_msgs/msg/Header'](stamp=_time(stamp), frame_id=frame_id),
        name=list(names),
        position=empty if position is None else np.asarray(position, dtype=np.float64),
        velocity=empty,
        effort=empty if effort is None else np.asarray(effort, dtype=np.float64))
    return bytes(store.serialize_cdr(msg, JOINT_STATE))


def multiarray_cdr(values: Array) -> bytes:
    """A ``std_msgs/msg/Float64MultiArray`` (empty layout) serialised as CDR."""
    store = typestore()
    layout = store.types['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0)
    msg = store.types[MULTIARRAY](layout=layout, data=np.asarray(values, dtype=np.float64))
    return bytes(store.serialize_cdr(msg, MULTIARRAY))


@dataclass(frozen=True)
class BagLayout:
    """How :func:`write_trajectory` lays out the pairs in a bag.

    Attributes
    ----------
    state_topic, control_topic : str
        Topics (default ``/state``, ``/control``).
    period : float
        Sampling period (s): step k is stamped ``start_ns + k * period``.
    start_ns : int
        Stamp of step 0 (ns since the epoch).
    mode : {'stamped', 'array'}
        ``stamped``: ``sensor_msgs/msg/JointState``, x in ``position``, u in ``effort``,
        both stamped ``header.stamp``. ``array``: ``std_msgs/msg/Float64MultiArray``.
    state_names, control_names : tuple of str
        Joint names (empty: ``x1..xn`` and ``u1..um``).
    """

    state_topic: str = STATE_TOPIC
    control_topic: str = CONTROL_TOPIC
    period: float = 0.1
    start_ns: int = DEFAULT_START_NS
    mode: str = 'stamped'
    state_names: tuple[str, ...] = ()
    control_names: tuple[str, ...] = ()


def write_trajectory(path: str | Path, xs: Array, us: Array, *,
                     layout: BagLayout | None = None, steps: Sequence[int] | None = None,
                     storage: str | None = None, progress: bool | None = None,
                     stream: TextIO | None = None) -> Path:
    """Write pairs ``(x_k, u_k)`` as a rosbag2 the estimator node (and ``ros2 bag``) reads.

    Parameters
    ----------
    path : str or Path
        ``run.mcap`` / ``run.db3`` (one file) or a directory name; must not exist.
    xs : ndarray (K, n)
    us : ndarray (K, m)
    layout : BagLayout, optional
        Topics, stamps, message types and names (default: :class:`BagLayout`).
    steps : sequence of int, optional
        Step labels (default ``0..K-1``); a jump leaves a hole in the stamps, which the
        estimator sees as a missing step, as with a CSV.
    storage : {'mcap', 'sqlite3'}, optional
        For a directory bag (default mcap).
    progress : bool, optional
        Progress on ``stream`` (default stderr); ``None``: on a terminal, or in a log for
        at least :data:`PROGRESS_MIN_MESSAGES` messages.

    Returns
    -------
    Path
        The bag written. Each message's receive time (the bag timestamp) is its stamp.
    """
    lay = layout if layout is not None else BagLayout()
    period, mode = lay.period, lay.mode
    state_topic, control_topic = lay.state_topic, lay.control_topic
    xa = np.asarray(xs, dtype=np.float64)
    ua = np.asarray(us, dtype=np.float64)
    if xa.ndim != 2 or ua.ndim != 2 or xa.shape[0] != ua.shape[0]:
        msg = f'xs and us must be 2-D with the same number of rows; got {xa.shape}, {ua.shape}'
        raise BagError(msg)
    if not period > 0.0:
        msg = f'period must be positive, got {period}'
        raise BagError(msg)
    if mode not in ('stamped', 'array'):
        msg = f"unknown mode {mode!r}; expected 'stamped' or 'array'"
        raise BagError(msg)
    labels = list(range(xa.shape[0])) if steps is None else [int(k) for k in steps]
    if len(labels) != xa.shape[0]:
        msg = f'{len(labels)} step labels for {xa.shape[0]} pairs'
        raise BagError(msg)
    x_names = list(lay.state_names) or [f'x{i + 1}' for i in range(xa.shape[1])]
    u_names = list(lay.control_names) or [f'u{i + 1}' for i in range(ua.shape[1])]
    period_ns = round(period * 1e9)
    msgtype = MODE_TYPES[mode]
    bar = make_progress(2 * len(labels), sys.stderr if stream is None else stream,
                        'writing', progress)
    with BagWriter(path, storage) as bag:
        bag.add_topic(state_topic, msgtype)
        bag.add_topic(control_topic, msgtype)
        for i, (k, x, u) in enumerate(zip(labels, xa, ua, strict=True)):
            stamp = int(lay.start_ns) + (k - labels[0]) * period_ns
            if mode == 'stamped':
                bag.write(state_topic, stamp, joint_state_cdr(stamp, x_names, position=x))
                bag.write(control_topic, stamp, joint_state_cdr(stamp, u_names, effort=u))
            else:
                bag.write(state_topic, stamp, multiarray_cdr(x))
                bag.write(control_topic, stamp, multiarray_cdr(u))
            if bar is not None:
                bar.update(2 * (i + 1), final=i + 1 == len(labels))
    return Path(path)


# --------------------------------------------------------------------------- reading
def read_error(path: str | Path, exc: BaseException) -> BagError:
    """The :class:`BagError` for a storage failure ``exc`` while reading ``path``."""
    text = ' '.join(str(exc).split()) or type(exc).__name__  # one line
    if len(text) > 300:
        text = text[:297] + '...'
    return BagError(f'{path}: cannot read the bag, truncated or corrupted? ({text})')


def open_reader(path: str | Path) -> Reader:
    """Open a bag (file or directory) for reading; every failure is a :class:`BagError`."""
    from rosbags.rosbag2 import Reader  # noqa: PLC0415

    p = Path(path)
    if not p.exists():
        msg = f'{path}: no such bag (file or rosbag2 directory)'
        raise BagError(msg)
    if p.is_dir() and not (p / 'metadata.yaml').exists():
        msg = (f'{path}: a directory without metadata.yaml is not a rosbag2 bag (if its '
               f'recorder was killed: sioc bag reindex {path})')
        raise BagError(msg)
    if p.is_file() and p.suffix == '.mcap':
        _check_mcap_ends(p)
    try:
        reader = Reader(p)
        reader.open()
    except PermissionError as exc:
        msg = f'{path}: cannot read the bag ({exc.strerror or exc})'
        raise BagError(msg) from None
    except Exception as exc:  # noqa: BLE001 - rosbags, sqlite (apsw), yaml, struct... all mean "bad bag"
        raise read_error(path, exc) from None
    return reader


def _check_mcap_ends(path: Path) -> None:
    """A clear :class:`BagError` for an MCAP file cut short (its recorder killed)."""
    magic = b'\x89MCAP0\r\n'
    size = path.stat().st_size
    try:
        with path.open('rb') as fh:
            head = fh.read(8)
            fh.seek(max(0, size - 8))
            tail = fh.read(8)
    except OSError as exc:
        msg = f'{path}: cannot read the bag ({exc.strerror or exc})'
        raise BagError(msg) from None
    if head == magic and (size < 8 + 37 or tail != magic):
        msg = (f'{path}: truncated MCAP ({size} bytes, no footer): if its recorder was '
               f'killed, sioc bag reindex {path} makes what it wrote readable')
        raise BagError(msg)


def list_topics(reader: Reader) -> dict[str, tuple[str, int]]:
    """``{topic: (type, message count)}`` of an open reader."""
    out: dict[str, tuple[str, int]] = {}
    for conn in reader.connections:
        typ, count = out.get(conn.topic, (conn.msgtype, 0))
        out[conn.topic] = (typ, count + conn.msgcount)
    return out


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


def _storage_files(path: Path) -> list[Path]:
    """The storage files of a directory bag, in the order of its ``metadata.yaml``."""
    import yaml  # noqa: PLC0415

    try:
        info = yaml.safe_load((path / 'metadata.yaml').read_text(encoding='utf-8'))
        info = info['rosbag2_bagfile_information']
        names = [Path(str(f)).name for f in info['relative_file_paths']]
        compressed = bool(info.get('compression_mode'))
    except (OSError, yaml.YAMLError, KeyError, TypeError) as exc:
        raise read_error(path, exc) from None
    if compressed:
        msg = (f'{path}: metadata.yaml and the compressed storage files disagree about the '
               'topics (no message matches); re-index the bag (ros2 bag reindex)')
        raise BagError(msg)
    return [path / name for name in names]


def bag_messages(reader: Reader, path: str | Path,
                 topics: Sequence[str] | None = None) -> Iterator[tuple[Connection, int, bytes]]:
    """``(connection, receive time ns, CDR bytes)`` of ``topics`` (default all), in order.

    Storage failures part-way (truncation, bad chunk) become a :class:`BagError`. A
    directory whose ``metadata.yaml`` describes the topics differently from its storage
    files (e.g. other QoS values after a re-index or a conversion: ``rosbags`` then
    matches no message, seen on bags written by rosbag2 itself) is read file by file,
    each with its own topic records.
    """
    conns = [c for c in reader.connections if topics is None or c.topic in topics]
    if not conns:
        return
    expected = sum(c.msgcount for c in conns)
    got = 0
    messages = reader.messages(connections=conns)
    while True:
        try:
            item = next(messages, None)
        except Exception as exc:  # noqa: BLE001 - storage errors mid-file: a bad bag
            raise read_error(path, exc) from None
        if item is None:
            break
        got += 1
        yield item
    if got or not expected or not Path(path).is_dir():
        return
    for file in _storage_files(Path(path)):
        sub = open_reader(file)
        try:
            mine = [c for c in sub.connections if topics is None or c.topic in topics]
            if not mine:
                continue  # (an empty filter would mean every topic)
            messages = sub.messages(connections=mine)
            while True:
                try:
                    item = next(messages, None)
                except Exception as exc:  # noqa: BLE001 - storage errors mid-file
                    raise read_error(file, exc) from None
                if item is None:
                    break
                yield item
        finally:
            sub.close()


# --------------------------------------------------------------------------- info
def _is_service_event(topic: str, msgtype: str) -> bool:
    """rosbag2's test for a service event topic (``/srv/…_Event`` on ``…/_service_event``)."""
    return ('/srv/' in msgtype and msgtype.endswith('_Event')
            and topic.endswith('/_service_event'))


def _time_text(ns: int) -> str:
    """``Nov 14 2023 22:13:20.000000000 (1700000000.000000000)``, local time as rosbag2."""
    sec, frac = divmod(int(ns), 1_000_000_000)
    local = time.localtime(sec)
    return (f"{time.strftime('%b %e %Y', local)} {time.strftime('%H:%M:%S', local)}."
            f'{frac:09d} ({sec}.{frac:09d})')


def _size_text(size: int) -> str:
    value, unit = float(size), 0
    units = ('B', 'KiB', 'MiB', 'GiB', 'TiB')
    while value >= 1024 and unit < len(units) - 1:
        value /= 1024
        unit += 1
    return f'{value:.0f} {units[unit]}' if unit == 0 else f'{value:.1f} {units[unit]}'


def qos_text(profile: Qos) -> str:
    """One offered QoS profile in a line: ``reliable, transient_local, keep_last 1``.

    Deadline, lifespan and liveliness lease are shown only when not infinite.
    """
    history = profile.history.name.lower()
    parts = [profile.reliability.name.lower(), profile.durability.name.lower(),
             f'{history} {profile.depth}' if history == 'keep_last' else f'history {history}']
    for name in ('deadline', 'lifespan', 'liveliness_lease_duration'):
        value = getattr(profile, name)
        ns = int(value.sec) * 1_000_000_000 + int(value.nsec)
        if 0 < ns < INFINITE[0] * 1_000_000_000:
            parts.append(f'{name.split("_")[0]} {ns / 1e9:g} s')
    if profile.liveliness.name != 'AUTOMATIC':
        parts.append(f'liveliness {profile.liveliness.name.lower()}')
    return ', '.join(parts)


def embedded_distro(path: Path) -> str | None:
    """The ``ros_distro`` a single storage file holds (rosbags reads it from metadata.yaml only).

    A db3's ``schema`` table; an MCAP's ``rosbag2`` metadata record (the YAML of
    metadata.yaml, written at close near the file's end: its last 1 MiB is searched).
    """
    try:
        if path.suffix == '.db3':
            conn = sqlite3.connect(f'{path.resolve().as_uri()}?mode=ro', uri=True)
            try:
                row = conn.execute('SELECT ros_distro FROM schema').fetchone()
            finally:
                conn.close()
            return str(row[0]) if row and row[0] else None
        with path.open('rb') as fh:
            fh.seek(max(0, path.stat().st_size - (1 << 20)))
            found = re.findall(rb'ros_distro: ([A-Za-z0-9_]+)', fh.read())
        return found[-1].decode() if found else None
    except (OSError, sqlite3.Error):
        return None


def bag_info(path: str | Path, topic_names: bool = False) -> str:
    """What ``ros2 bag info`` prints for a bag, and the offered QoS of each topic.

    The first block is Jazzy's ``ros2 bag info`` layout (``rosbag2_py``'s
    ``format_bag_meta_data``: files, size, storage, distro, duration, start and end in
    local time, messages, one line per topic with type, count and serialisation
    format, services); ``ros2 bag info`` shows no QoS, so the profiles each topic's
    publishers offered follow in an ``Offered QoS:`` block. ``topic_names``: only the
    topic names, one a line (``ros2 bag info -t``).
    """
    p = Path(path)
    reader = open_reader(p)
    try:
        conns = list(reader.connections)
        topics: dict[str, list[Connection]] = {}
        for conn in conns:
            topics.setdefault(conn.topic, []).append(conn)
        if topic_names:
            return ''.join(f'{t}\n' for t, cs in topics.items()
                           if not _is_service_event(t, cs[0].msgtype))
        if p.is_dir():
            files = _storage_files(p)
            storage = storage_of(files[0] if files else p)[0] if files else 'unknown'
        else:
            files, storage = [p], storage_of(p)[0]
        count = reader.message_count
        start = reader.start_time if count else 0
        duration = reader.duration - 1 if count else 0  # rosbags' duration is end - start + 1
        distro = reader.ros_distro or (None if p.is_dir() else embedded_distro(p)) or 'unknown'
    finally:
        reader.close()
    size = sum(f.stat().st_size for f in files if f.exists())
    services = {t: cs for t, cs in topics.items() if _is_service_event(t, cs[0].msgtype)}
    indent = ' ' * 19
    out = ['', 'Files:             ' + (f'\n{indent}'.join(f.name for f in files))]
    out.append(f'Bag size:          {_size_text(size)}')
    out.append(f'Storage id:        {storage}')
    out.append(f'ROS Distro:        {distro}')
    sec, frac = divmod(duration, 1_000_000_000)
    out.append(f'Duration:          {sec}.{frac:09d}s')
    out.append(f'Start:             {_time_text(start)}')
    out.append(f'End:               {_time_text(start + duration)}')
    service_msgs = sum(c.msgcount for cs in services.values() for c in cs)
    out.append(f'Messages:          {count - service_msgs}')
    lines = [f'Topic: {t} | Type: {cs[0].msgtype} | Count: {sum(c.msgcount for c in cs)} | '
             f'Serialization Format: {cs[0].ext.serialization_format}'
             for t, cs in topics.items() if t not in services]
    out.append('Topic information: ' + f'\n{indent}'.join(lines))
    out.append(f'Service:           {len(services)}')
    svc = [f"Service: {t.removesuffix('/_service_event')} | "
           f"Type: {cs[0].msgtype.removesuffix('_Event')} | "
           f'Event Count: {sum(c.msgcount for c in cs)} | '
           f'Serialization Format: {cs[0].ext.serialization_format}'
           for t, cs in services.items()]
    out.append('Service information: ' + f"\n{' ' * 21}".join(svc))
    qos_lines = []
    for t, cs in topics.items():
        offered = [q for c in cs for q in getattr(c.ext, 'offered_qos_profiles', [])]
        texts = list(dict.fromkeys(qos_text(q) for q in offered))
        what = '; '.join(texts) if texts else 'none recorded'
        qos_lines.append(f'{t}: {what} ({len(offered)} publisher'
                         f"{'' if len(offered) == 1 else 's'})")
    out.append('Offered QoS:       ' + f'\n{indent}'.join(qos_lines))
    return '\n'.join(out) + '\n'


class Sample(NamedTuple):
    """One state or control message of a bag, converted (or why it could not be)."""

    kind: str  # 'state' | 'control'
    stamp: int  # header.stamp (stamped mode) or bag receive time (array mode), ns
    value: Array | None  # None when rejected
    error: MessageError | None


class PlayClock:
    """The bag time of ``sioc bag play``: when each message is due, and what ``/clock`` says.

    As rosbag2's player (``TimeControllerClock``), bag time advances with the steady
    clock from a reference: ``t = start + rate · (steady − steady₀)``, and a message of
    bag time ``t`` is due at ``steady₀ + (t − start) / rate``. The value published on
    ``/clock`` is, in addition, held:

    - never past the next message's time: a player running late (CPU load) holds the
      clock at that message until the message is out, so no subscriber sees the clock
      run ahead of data it has not received yet;
    - never backwards (each value is at least the previous one);
    - within ``[start, end]``, the times of the pass's first and last messages.

    Parameters
    ----------
    start, end : int
        Bag times (ns) of the first and last messages of a pass.
    rate : float
        Playback speed factor.
    steady : float
        Steady time (s) at which bag time ``start`` plays.
    """

    def __init__(self, start: int, end: int, rate: float, steady: float) -> None:
        self.start, self.end = int(start), max(int(end), int(start))
        self.rate = float(rate)
        self.steady0 = float(steady)
        self.last = self.start

    def due(self, stamp: int) -> float:
        """Steady time (s) at which the message of bag time ``stamp`` is due."""
        return self.steady0 + (stamp - self.start) / 1e9 / self.rate

    def tick(self, steady: float, next_stamp: int) -> int:
        """The ``/clock`` value at ``steady`` while the message ``next_stamp`` waits."""
        projected = self.start + round((steady - self.steady0) * self.rate * 1e9)
        return self._hold(min(projected, next_stamp))

    def reached(self, stamp: int) -> int:
        """The ``/clock`` value right before the message of bag time ``stamp`` goes out."""
        return self._hold(stamp)

    def _hold(self, value: int) -> int:
        self.last = max(self.last, min(max(value, self.start), self.end))
        return self.last


class Progress:
    """Progress of a bag operation on a stream (stderr), never on stdout.

    On a terminal a ``tqdm`` bar (count, rate, ETA; a plain counter with its rate when
    ``total`` is unknown); elsewhere (a log, a pipe) one line per 10 % with the rate
    and the time left, so that logs stay readable.
    """

    def __init__(self, total: int | None, stream: TextIO, label: str = 'bag',
                 unit: str = 'msgs') -> None:
        self.total = None if total is None else max(int(total), 1)
        self.stream = stream
        self.label = label
        self.unit = unit
        self.tty = bool(getattr(stream, 'isatty', lambda: False)())
        self._start = time.monotonic()
        self._decile = -1
        self._bar: Any = None
        if self.tty:
            from tqdm import tqdm  # noqa: PLC0415

            self._bar = tqdm(total=self.total, file=stream, desc=label, unit=f' {unit}',
                             mininterval=0.2, dynamic_ncols=True, leave=True)

    def update(self, done: int, final: bool = False) -> None:
        """Show ``done`` units so far (``final``: the last call)."""
        if self._bar is not None:
            self._bar.update(done - self._bar.n)
            if final:
                self._bar.close()
            return
        if self.total is None:
            return
        frac = min(done / self.total, 1.0)
        decile = int(10 * frac)
        if decile in (self._decile, 0) and not final:
            return
        self._decile = decile
        elapsed = time.monotonic() - self._start
        rate = done / elapsed if elapsed > 0 else 0.0
        left = (self.total - done) / rate if rate > 0 else 0.0
        self.stream.write(f'{self.label}: {100 * frac:5.1f}% {done}/{self.total} {self.unit}, '
                          f'{rate:.0f} {self.unit}/s, ETA {_clock_text(left)}\n')
        self.stream.flush()

    def note(self, text: str) -> None:
        """A short text after a terminal bar (e.g. the messages recorded so far)."""
        if self._bar is not None:
            self._bar.set_postfix_str(text, refresh=False)

    def close(self) -> None:
        """End a terminal bar (done, or an interrupted operation)."""
        if self._bar is not None:
            self._bar.close()


def make_progress(total: int | None, stream: TextIO, label: str = 'bag',
             show: bool | None = None) -> Progress | None:
    """A :class:`Progress` if wanted, else ``None``.

    Wanted: ``show``; by default on a terminal, or in a log for at least
    :data:`PROGRESS_MIN_MESSAGES` messages.
    """
    tty = bool(getattr(stream, 'isatty', lambda: False)())
    if show is None:
        show = tty or (total is not None and total >= PROGRESS_MIN_MESSAGES)
    return Progress(total, stream, label) if show else None


def _clock_text(seconds: float) -> str:
    minutes, secs = divmod(round(seconds), 60)
    return f'{minutes // 60}:{minutes % 60:02d}:{secs:02d}'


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
    s_topic = _resolve(state_topic or (JOINT_STATES_TOPIC if joint_states else STATE_TOPIC))
    c_topic = s_topic if joint_states else _resolve(control_topic or CONTROL_TOPIC)
    if s_topic == c_topic and not joint_states:
        msg = f"state and control topics are both '{s_topic}'"
        raise BagError(msg)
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
            conn, timestamp, raw = item
            count += 1
            if bar is not None:
                bar.update(count)
            kind = ('joint_states' if joint_states else
                    'state' if conn.topic == s_topic else 'control')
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
                yield Sample(kind, int(timestamp), None, error)
                continue
            yield _sample(obj, kind, int(timestamp), reader, mode == 'array')
        if bar is not None:
            bar.update(count, final=True)
    finally:
        bag_reader.close()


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


def run_bag(problem: Problem, estimator: OnlineEstimator, path: str | Path,
            state_topic: str | None = None, control_topic: str | None = None,
            progress: bool | None = None, stream: TextIO | None = None,
            strict: bool = False) -> tuple[list[Estimate], LiveEstimator]:
    """Feed a bag to :class:`sioc_ros.pipeline.live.LiveEstimator`, the live node's message logic.

    Same settings (the problem's ``input.*`` keys), same pairing
    (:class:`~sioc_core.pairing.StampPairer` or arrival order), same missing-step
    decisions (:class:`~sioc_core.pairing.StepClock`: ``estimator.break_sequence()``
    before a pair after a hole), same rejection counters as the node.

    Returns
    -------
    records : list of Estimate
        One per pair. ``step`` counts time steps: +1 for a consecutive pair, +the
        number of periods across a missing step, so a bag made from a CSV (holes
        included) gives the CSV's step labels.
    live : LiveEstimator
        Its ``counts``, ``rejected`` and ``missing_steps`` say what was dropped and why.

    Raises
    ------
    BagError
        With ``strict``, at the first message the node would reject (naming it).
    """
    try:
        live = LiveEstimator(problem, estimator=estimator)
    except ValueError as exc:
        raise BagError(str(exc)) from None
    s = live.settings
    records: list[Estimate] = []
    step, last = -1, None

    def add(processed: list[Processed]) -> None:
        nonlocal step, last
        for item in processed:
            stamp = item.pair.stamp
            period = live.clock.period
            if last is None:
                step = 0
            elif item.follows or not period:
                step += 1
            else:
                step += max(2, round((stamp - last) / (period * 1e9)))
            last = stamp
            records.append(item.estimate._replace(step=step))

    for sample in read_samples(path, problem.model.n, problem.model.m,
                               state_topic=state_topic, control_topic=control_topic,
                               mode=s.mode, velocity=s.velocity, progress=progress,
                               stream=stream, reader=live.reader):
        if sample.error is not None:
            if strict:
                msg = (f'{path}: {sample.kind} message received at t={sample.stamp} ns: '
                       f'{sample.error}')
                raise BagError(msg)
            live.reject(sample.error.reason, sample.kind)
            continue
        if sample.kind == 'joint_states':  # one message: x then u
            n = problem.model.n
            add(live.joint_state(sample.stamp, sample.value[:n], sample.value[n:]))
        elif sample.kind == 'state':
            add(live.state(sample.stamp, sample.value))
        else:
            add(live.control(sample.stamp, sample.value))
    add(live.flush())  # pairs still held by the step clock at the end
    return records, live


def _drop_summary(live: LiveEstimator) -> str:
    parts = [f'{k} {v}' for k, v in sorted(live.rejected.items()) if v]
    if live.missing_steps:
        parts.append(f'missing steps {live.missing_steps}')
    return ', '.join(parts)


def estimate_bag(problem: Problem, estimator: OnlineEstimator, path: str | Path,
                 state_topic: str | None = None, control_topic: str | None = None,
                 progress: bool | None = None, stream: TextIO | None = None,
                 strict: bool = False, counts: dict[str, int] | None = None,
                 ) -> list[Estimate]:
    """Run ``estimator`` over the pairs of a bag, as the live node would (see :func:`run_bag`).

    What was dropped (by reason) and the missing steps are counted in one
    ``sioc: warning:`` line on ``stream`` (stderr); ``counts``, when given, receives
    ``bad_input`` (messages dropped, pairs refused) and ``missing_steps``.

    Raises
    ------
    BagError
        Bad bag, topic or type (see :func:`read_samples`), a bag whose messages gave no
        pair at all (the reasons are named), or with ``strict`` a message the node would
        reject or a pair the estimator refuses.
    """
    stream = sys.stderr if stream is None else stream
    records, live = run_bag(problem, estimator, path, state_topic, control_topic, progress,
                            stream, strict)
    if strict and live.rejected['estimator_error']:
        msg = f'{path}: the estimator refused a pair (estimator_error)'
        raise BagError(msg)
    dropped = _drop_summary(live)
    c = live.counts
    if counts is not None:
        counts['bad_input'] = sum(live.rejected.values())
        counts['missing_steps'] = live.missing_steps
    if not records:
        got = f"{c['state_messages']} state and {c['control_messages']} control messages"
        msg = f'{path}: no (state, control) pair in the bag ({got}'
        msg += f'; dropped: {dropped})' if dropped else ')'
        raise BagError(msg)
    if dropped:
        stream.write(f"sioc: warning: {path}: {c['pairs']} pairs; dropped: {dropped}\n")
    return records
