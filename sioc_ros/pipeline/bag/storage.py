"""Storage choices shared by reading and writing: the type store, plugins, QoS profiles."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sioc_ros.pipeline.bag.errors import BagError

if TYPE_CHECKING:
    from rosbags.interfaces import Qos
    from rosbags.typesys.store import Typestore

__all__ = ['INFINITE', 'VERSION', 'default_qos', 'qos_time', 'storage_of', 'typestore']

#: rosbag2 metadata version written (Jazzy's rosbag2 0.26 writes 9).
VERSION = 9
#: ``RMW_DURATION_INFINITE`` as rosbag2 stores it (sec, nsec).
INFINITE = (9_223_372_036, 854_775_807)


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
