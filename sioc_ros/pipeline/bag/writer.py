"""Writing a bag: :class:`BagWriter`, crash-safe through :mod:`sioc_ros.pipeline.recording`."""

from __future__ import annotations

import shutil
import sqlite3
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING

from sioc_core.errors import SiocError
from sioc_ros.pipeline.bag.errors import BagError, BagWriteError
from sioc_ros.pipeline.bag.storage import VERSION, default_qos, storage_of, typestore

if TYPE_CHECKING:
    from collections.abc import Sequence
    from types import TracebackType

    from rosbags.interfaces import Connection, Qos

    from sioc_ros.pipeline.recording import InPlaceWriter

__all__ = ['BagWriter']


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
