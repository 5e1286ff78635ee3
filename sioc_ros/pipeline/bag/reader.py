"""Reading a bag: open it, list its topics, iterate its messages; failures are BagErrors."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from sioc_ros.pipeline.bag.errors import BagError

if TYPE_CHECKING:
    from collections.abc import Iterator, Sequence

    from rosbags.interfaces import Connection
    from rosbags.rosbag2 import Reader

__all__ = ['bag_messages', 'list_topics', 'open_reader', 'read_error', 'storage_files']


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


def storage_files(path: Path) -> list[Path]:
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
    for file in storage_files(Path(path)):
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
