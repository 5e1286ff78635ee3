"""Crash-safe rosbag2 storage for ``sioc bag record``, and the recovery of a killed bag.

rosbags' writers keep a bag readable only once :meth:`close` ran: its MCAP writer
buffers 1 MiB chunks and writes the summary and footer at the end; its sqlite3 writer
holds one transaction open until then. A recorder killed with ``kill -9`` (or a full
disk) then loses everything. rosbag2 writes at the user's path as it goes: MCAP is
append-only, and its ``resilient`` sqlite3 preset commits often in WAL mode. So here:

- :class:`InPlaceWriter` (a rosbags ``Writer``) writes the storage file where the user
  asked: ``run.mcap`` / ``run.db3`` is the file itself, a directory bag holds
  ``<name>.mcap`` (or ``.db3``) and, once closed, ``metadata.yaml``;
- MCAP: a chunk is closed and flushed to the file every :data:`CHUNK_MESSAGES` messages
  or :data:`CHUNK_SECONDS` s (also when no message comes: :meth:`InPlaceWriter.flush_due`);
- sqlite3: WAL journal, ``synchronous=NORMAL`` (rosbag2's ``resilient`` preset), a commit
  and a passive checkpoint at the same points;
- :func:`recover` (``sioc bag reindex``) makes a killed bag readable: an MCAP cut after
  its last complete record gets a footer (readers then scan it), a db3's WAL is
  checkpointed into it, and a directory bag gets its ``metadata.yaml``.

A kill therefore loses at most the last :data:`CHUNK_MESSAGES` messages or
:data:`CHUNK_SECONDS` s of them.
"""

from __future__ import annotations

import os
import sqlite3
import struct
import time
from contextlib import suppress
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionMode
from rosbags.rosbag2.storage_mcap import McapWriter
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer

from sioc_core.errors import SiocError

if TYPE_CHECKING:
    from rosbags.interfaces import Connection

__all__ = ['CHUNK_MESSAGES', 'CHUNK_SECONDS', 'InPlaceWriter', 'RecoveryError', 'recover']

#: A chunk (MCAP) or a transaction (sqlite3) holds at most this many messages ...
CHUNK_MESSAGES = 50
#: ... or the messages of this many seconds (steady clock) ...
CHUNK_SECONDS = 0.5
#: ... or this many bytes, whichever comes first.
CHUNK_BYTES = 1 << 20

#: Room kept free while recording (the ``<bag>-reserve`` file beside a file bag, or
#: ``reserve`` in a directory bag): on a full disk it is released so the bag can still be
#: finished (a db3's last commit checkpointed, an MCAP's index and footer, metadata.yaml).
RESERVE_BYTES = 2 * CHUNK_BYTES + (256 << 10)

MAGIC = b'\x89MCAP0\r\n'
_RECORD = struct.Struct('<BQ')  # MCAP record: opcode, content length


class RecoveryError(SiocError):
    """A bag :func:`recover` cannot make readable."""


class _FileAt:
    """A stand-in directory for rosbags' storage writers: ``/ anything`` is ``file``.

    They name their file ``<dir>/<dir name>.<ext>``; a single-file bag is the user's file.
    """

    name = ''

    def __init__(self, file: Path) -> None:
        self.file = file

    def __truediv__(self, other: str) -> Path:
        return self.file


class _Pacing:
    """When the pending chunk / transaction is due: its message count and age."""

    def __init__(self) -> None:
        self.pending = 0
        self.bytes = 0
        self.since = 0.0

    def wrote(self, size: int) -> bool:
        if not self.pending:
            self.since = time.monotonic()
            self.bytes = 0
        self.pending += 1
        self.bytes += size
        return self.due()

    def due(self) -> bool:
        return self.pending >= CHUNK_MESSAGES or self.bytes >= CHUNK_BYTES or (
            self.pending > 0 and time.monotonic() - self.since >= CHUNK_SECONDS)


#: The distro a bag says it was recorded on (``ros2 bag info``'s "ROS Distro"), as Jazzy's
#: rosbag2 writes it; rosbags itself writes ``rosbags``.
ROS_DISTRO = 'jazzy'


def _as_jazzy(metadata: str) -> str:
    """The metadata YAML of rosbags with :data:`ROS_DISTRO` for its ``ros_distro: rosbags``."""
    return metadata.replace('ros_distro: rosbags', f'ros_distro: {ROS_DISTRO}')


class ChunkedMcapWriter(McapWriter):
    """rosbags' MCAP storage, with small chunks flushed to the file as they close."""

    def __init__(self, path: Any, compression: CompressionMode) -> None:
        super().__init__(path, compression)
        self.pacing = _Pacing()
        self.bio.flush()  # the header is on disk from the start

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None:
        chunks = len(self.chunks)
        super().write(connection, timestamp, data)  # (closes a chunk above 1 MiB itself)
        if len(self.chunks) > chunks:
            self.pacing.pending = 0
            self.bio.flush()
        elif self.pacing.wrote(len(data)):
            self.flush()

    def flush(self) -> None:
        """Close the pending chunk (if it holds a message) and flush it to the file."""
        if self.pacing.pending:
            self.close_chunk()
            self.pacing.pending = 0
        self.bio.flush()

    def close(self, version: int, metadata: str) -> None:
        super().close(version, _as_jazzy(metadata))  # the file's rosbag2 metadata record


class WalSqlite3Writer(Sqlite3Writer):
    """rosbags' sqlite3 storage in WAL mode, committing every chunk's worth of messages."""

    def __init__(self, path: Any, compression: CompressionMode) -> None:
        super().__init__(path, compression)
        self.conn.commit()  # the schema
        self.conn.execute('PRAGMA journal_mode=WAL')
        self.conn.execute('PRAGMA synchronous=NORMAL')
        self.pacing = _Pacing()

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None:
        super().write(connection, timestamp, data)
        if self.pacing.wrote(len(data)):
            self.flush()

    def flush(self) -> None:
        """Commit, then copy the WAL into the database file (readers open it immutable)."""
        if self.pacing.pending:
            self.conn.commit()
            self.pacing.pending = 0
            self.conn.execute('PRAGMA wal_checkpoint(PASSIVE)')

    def close(self, version: int, metadata: str) -> None:
        super().close(version, _as_jazzy(metadata))  # commits
        conn = sqlite3.connect(str(self.path))
        try:  # back to a self-contained file: the WAL folded in and removed
            with conn:
                conn.execute('UPDATE schema SET ros_distro = ?', (ROS_DISTRO,))
            conn.execute('PRAGMA journal_mode=DELETE')
        finally:
            conn.close()

    def abort(self) -> None:
        """Close without committing the pending messages."""
        try:
            self.conn.rollback()
        finally:
            self.conn.close()


class InPlaceWriter(Writer):
    """A rosbags ``Writer`` that writes at the user's path and stays recoverable.

    Parameters
    ----------
    path : Path
        The bag: a storage file (``single``) or a rosbag2 directory.
    plugin : StoragePlugin
    single : bool
        ``path`` is the storage file itself (no directory, no metadata.yaml).
    """

    STORAGE_PLUGINS = {StoragePlugin.MCAP: ChunkedMcapWriter,  # noqa: RUF012 - as rosbags
                       StoragePlugin.SQLITE3: WalSqlite3Writer}

    def __init__(self, path: Path, plugin: StoragePlugin, single: bool, version: int) -> None:
        super().__init__(path, version=version, storage_plugin=plugin)  # type: ignore[arg-type]
        self.single = single
        if single:  # rosbags writes metadata.yaml on close: beside, then removed
            self.metapath = path.with_name(f'.{path.name}.metadata.yaml')
        self.reserve = reserve_path(path, single)

    def open(self) -> None:
        """Create the storage file (and the directory of a directory bag)."""
        if not self.single:
            super().open()
        else:
            cls = self.STORAGE_PLUGINS[self.storage_plugin]
            self.storage = cls(_FileAt(self.path), self.compression_mode)  # type: ignore[arg-type]
        try:  # allocated blocks (a sparse file would free nothing)
            with self.reserve.open('wb') as fh:
                os.posix_fallocate(fh.fileno(), 0, RESERVE_BYTES)
        except OSError:  # no room even for it: record without
            self.release_reserve()

    def release_reserve(self) -> None:
        """Give the reserved room back (a full disk; the end of the recording)."""
        self.reserve.unlink(missing_ok=True)

    def flush_due(self) -> None:
        """Flush the pending messages if they are due (call it now and then when idle)."""
        storage: Any = self.storage
        if storage is not None and storage.pacing.due():
            storage.flush()

    def abort_storage(self) -> None:
        """Close the storage file as it is (after a failed write; :func:`recover` next)."""
        storage, self.storage = self.storage, None
        if storage is not None:
            with suppress(Exception):  # a full disk refuses the buffered bytes too
                storage.abort()

    def close(self) -> None:
        """Flush, write the index (and a directory bag's metadata.yaml)."""
        super().close()
        if self.single:
            self.metapath.unlink(missing_ok=True)
        else:
            self.metapath.write_text(_as_jazzy(self.metapath.read_text('utf8')), 'utf8')
        self.release_reserve()


def reserve_path(path: Path, single: bool) -> Path:
    """Where :class:`InPlaceWriter` keeps its :data:`RESERVE_BYTES` while recording."""
    return path.with_name(f'{path.name}-reserve') if single else path / 'reserve'


# --------------------------------------------------------------------------- recovery
def recover(path: str | Path) -> str:
    """Make the bag at ``path`` readable after its recorder was killed; says what it did.

    A bag that needs nothing is left unchanged. Raises :class:`RecoveryError` when
    ``path`` is no bag this can repair.
    """
    p = Path(path)
    reserve_path(p, not p.is_dir()).unlink(missing_ok=True)  # left by a killed recorder
    if p.is_dir():
        files = sorted([*p.glob('*.mcap'), *p.glob('*.db3')])
        if not files:
            msg = f'{path}: no .mcap or .db3 storage file in the directory'
            raise RecoveryError(msg)
        done = [_recover_file(f) for f in files]
        if not (p / 'metadata.yaml').exists():
            count = _write_metadata(p, files)
            done.append(f'wrote metadata.yaml ({count} messages)')
        return '; '.join(done)
    if not p.exists():
        msg = f'{path}: no such bag'
        raise RecoveryError(msg)
    return _recover_file(p)


def _recover_file(path: Path) -> str:
    if path.suffix == '.mcap':
        return _recover_mcap(path)
    if path.suffix == '.db3':
        return _recover_db3(path)
    msg = f'{path}: not an .mcap or .db3 storage file'
    raise RecoveryError(msg)


def _recover_mcap(path: Path) -> str:
    """Cut after the last complete record and add a footer; summary-less, readers scan."""
    with path.open('r+b') as fh:
        data = fh.read()
        if not data.startswith(MAGIC):
            msg = f'{path}: not an MCAP file (no magic bytes at its start)'
            raise RecoveryError(msg)
        if len(data) >= len(MAGIC) + 37 and data.endswith(MAGIC) and data[-37] == 0x02:
            return f'{path.name}: complete, nothing to do'
        end, records = _complete_records(data)
        if records == 0:
            msg = (f'{path}: {len(data)} bytes, not even a complete MCAP header: nothing '
                   'was recorded')
            raise RecoveryError(msg)
        fh.seek(end)
        fh.truncate()
        fh.write(_RECORD.pack(0x0F, 4) + b'\x00' * 4)  # DataEnd, no CRC
        fh.write(_RECORD.pack(0x02, 20) + b'\x00' * 20)  # Footer: no summary, no CRC
        fh.write(MAGIC)
    cut = len(data) - end
    return f'{path.name}: footer added after {records} records' + (
        f' ({cut} bytes of an incomplete record dropped)' if cut else '')


def _complete_records(data: bytes) -> tuple[int, int]:
    """End offset of the last complete MCAP record (chunks, indexes) and their count."""
    o, count = len(MAGIC), 0
    while o + _RECORD.size <= len(data):
        op, size = _RECORD.unpack_from(data, o)
        if op in (0x0F, 0x02) or o + _RECORD.size + size > len(data):
            break  # (a DataEnd or footer of a cut summary: written again)
        o += _RECORD.size + size
        count += 1
    return o, count


def _recover_db3(path: Path) -> str:
    """Open read-write (sqlite replays the WAL), checkpoint it in, leave no WAL."""
    wal = path.with_name(path.name + '-wal')
    had_wal = wal.exists()
    try:
        conn = sqlite3.connect(str(path))
        try:
            (count,) = conn.execute('SELECT COUNT(*) FROM messages').fetchone()
            conn.execute('PRAGMA journal_mode=DELETE')
        finally:
            conn.close()
    except sqlite3.DatabaseError as exc:
        msg = f'{path}: not a readable sqlite3 bag ({exc})'
        raise RecoveryError(msg) from None
    return (f'{path.name}: {count} messages' + (', WAL checkpointed into the file'
                                                 if had_wal else ', nothing to do'))


def _write_metadata(directory: Path, files: list[Path]) -> int:
    """``metadata.yaml`` of a directory bag, from what its storage files hold."""
    import yaml  # noqa: PLC0415
    from rosbags.rosbag2 import Reader  # noqa: PLC0415
    from rosbags.rosbag2.metadata import dump_qos_v9  # noqa: PLC0415

    topics: dict[tuple[str, str], dict[str, Any]] = {}
    files_meta, total, start, end = [], 0, 2**63 - 1, 0
    for file in files:
        with Reader(file) as reader:
            count = reader.message_count
            first, last = (reader.start_time, reader.end_time) if count else (0, 0)
            for conn in reader.connections:
                ext: Any = conn.ext
                entry = topics.setdefault((conn.topic, conn.msgtype), {
                    'topic_metadata': {
                        'name': conn.topic, 'type': conn.msgtype,
                        'serialization_format': ext.serialization_format,
                        'offered_qos_profiles': dump_qos_v9(ext.offered_qos_profiles),
                        'type_description_hash': conn.digest},
                    'message_count': 0})
                entry['message_count'] += conn.msgcount
        files_meta.append({'path': file.name,
                           'starting_time': {'nanoseconds_since_epoch': first},
                           'duration': {'nanoseconds': max(0, last - first)},
                           'message_count': count})
        total += count
        if count:
            start, end = min(start, first), max(end, last)
    storage = 'mcap' if files[0].suffix == '.mcap' else 'sqlite3'
    info = {'version': 9, 'storage_identifier': storage,
            'relative_file_paths': [f.name for f in files],
            'duration': {'nanoseconds': max(0, end - start) if total else 0},
            'starting_time': {'nanoseconds_since_epoch': start if total else 0},
            'message_count': total,
            'topics_with_message_count': list(topics.values()),
            'compression_format': '', 'compression_mode': '',
            'files': files_meta, 'custom_data': None, 'ros_distro': ROS_DISTRO}
    text = yaml.safe_dump({'rosbag2_bagfile_information': info}, default_flow_style=False)
    tmp = directory / 'metadata.yaml.tmp'
    tmp.write_text(text, encoding='utf-8')
    tmp.replace(directory / 'metadata.yaml')
    return total
