"""``sioc bag info``: what ``ros2 bag info`` prints, and the offered QoS of each topic."""

from __future__ import annotations

import re
import sqlite3
import time
from pathlib import Path
from typing import TYPE_CHECKING

from sioc_ros.pipeline.bag.reader import open_reader, storage_files
from sioc_ros.pipeline.bag.storage import INFINITE, storage_of

if TYPE_CHECKING:
    from rosbags.interfaces import Connection, Qos

__all__ = ['bag_info', 'embedded_distro', 'qos_text']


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


def _is_service_event(topic: str, msgtype: str) -> bool:
    """rosbag2's test for a service event topic (``/srv/…_Event`` on ``…/_service_event``)."""
    return ('/srv/' in msgtype and msgtype.endswith('_Event')
            and topic.endswith('/_service_event'))


def _serialization_format(conn: Connection) -> str:
    """A rosbag2 connection's serialisation format (``cdr``)."""
    from rosbags.interfaces import ConnectionExtRosbag2  # noqa: PLC0415

    ext = conn.ext
    return ext.serialization_format if isinstance(ext, ConnectionExtRosbag2) else 'unknown'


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
            files = storage_files(p)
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
             f'Serialization Format: {_serialization_format(cs[0])}'
             for t, cs in topics.items() if t not in services]
    out.append('Topic information: ' + f'\n{indent}'.join(lines))
    out.append(f'Service:           {len(services)}')
    svc = [f"Service: {t.removesuffix('/_service_event')} | "
           f"Type: {cs[0].msgtype.removesuffix('_Event')} | "
           f'Event Count: {sum(c.msgcount for c in cs)} | '
           f'Serialization Format: {_serialization_format(cs[0])}'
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
