"""The recordings named by ``sioc fleet``'s INPUTS: bags, CSVs, directories and globs."""

from __future__ import annotations

import glob
import os
from pathlib import Path
from typing import NamedTuple

__all__ = ['RECORDING_SUFFIXES', 'Recording', 'find_recordings', 'recording']

#: File suffixes a directory is searched for (a rosbag2 directory is found by its
#: ``metadata.yaml``).
RECORDING_SUFFIXES = ('.csv', '.mcap', '.db3')
_GLOB = set('*?[')


class Recording(NamedTuple):
    """One recording: its absolute path and what a rerun compares (size, mtime)."""

    path: str
    size: int
    mtime_ns: int
    kind: str  # 'bag', 'csv' (any file that is not a bag is read as a CSV) or 'missing'

    @property
    def key(self) -> tuple[str, int, int]:
        """``(path, size, mtime_ns)``: a rerun skips a recording whose key it has a row of."""
        return (self.path, self.size, self.mtime_ns)


def _is_bag_dir(path: Path) -> bool:
    return path.is_dir() and (path / 'metadata.yaml').is_file()


def recording(path: str | Path) -> Recording:
    """The :class:`Recording` of one path.

    A rosbag2 directory: its files' total size and latest mtime; a path that does not
    exist: kind ``missing``, size and mtime -1.
    """
    p = Path(os.path.abspath(path))
    if _is_bag_dir(p):
        files = [f for f in p.iterdir() if f.is_file()]
        stats = [f.stat() for f in files]
        return Recording(str(p), sum(s.st_size for s in stats),
                         max(s.st_mtime_ns for s in stats), 'bag')
    try:
        st = p.stat()
    except OSError:
        return Recording(str(p), -1, -1, 'missing')
    kind = 'bag' if p.suffix in ('.mcap', '.db3') else 'csv'
    return Recording(str(p), st.st_size, st.st_mtime_ns, kind)


def _walk(root: Path) -> list[Path]:
    """Recordings under a directory: rosbag2 directories (not entered) and files by suffix."""
    found: list[Path] = []
    for here, dirs, files in os.walk(root):
        base = Path(here)
        bags = [d for d in dirs if _is_bag_dir(base / d)]
        found += [base / d for d in bags]
        dirs[:] = sorted(d for d in dirs if d not in bags and not d.startswith('.'))
        found += [base / f for f in files
                  if Path(f).suffix in RECORDING_SUFFIXES and not f.startswith('.')]
    return found


def find_recordings(inputs: list[str]) -> tuple[list[Recording], list[str]]:
    """The recordings of ``inputs``, sorted by path, each once, and what matched nothing.

    A bag (``.mcap`` / ``.db3`` file or rosbag2 directory) or any other file is one
    recording; another directory holds the bags and ``.csv`` / ``.mcap`` / ``.db3`` files
    below it; a pattern with ``*``, ``?`` or ``[`` (``**`` for any depth) is expanded
    and each match taken as above. A plain path that does not exist is kept (kind
    ``missing``): it becomes an error row, visible in the results.
    """
    paths: list[Path] = []
    unmatched: list[str] = []
    for item in inputs:
        if _GLOB & set(item) and not os.path.lexists(item):
            matches = sorted(glob.glob(item, recursive=True))
            if not matches:
                unmatched.append(item)
            candidates = [Path(m) for m in matches]
        else:
            candidates = [Path(item)]
        for path in candidates:
            if path.is_dir() and not _is_bag_dir(path):
                inside = _walk(path)
                if not inside:
                    unmatched.append(str(path))
                paths += inside
            else:
                paths.append(path)
    unique = {os.path.abspath(p): p for p in paths}
    return [recording(p) for p in sorted(unique)], unmatched
