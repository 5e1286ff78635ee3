"""Freeze a venv and merge freezes of several Pythons into one constraints file.

``python scripts/lockfile.py freeze``  (with the venv's Python) prints ``# python X.Y.Z``
and one ``name==version`` per distribution pip installed there, the editable project
excluded. Unlike ``pip freeze`` it skips the metadata directories that ROS wheels carry
inside them (``rclpy 7.1.5`` next to the installed ``ros-rclpy 7.1.6``): pip did not
install those, so they name nothing that can be pinned.

``python scripts/lockfile.py merge OUT FREEZE... [--note LINE]...`` writes OUT: a package
with one version on every Python gets one line; otherwise each Python gets its own line
with a ``python_version`` marker.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from importlib import metadata
from pathlib import Path

PROJECT = 'sioc-ros'


def canonical(name: str) -> str:
    """PEP 503 normalised name: lower case, runs of ``-_.`` as one ``-``."""
    return re.sub(r'[-_.]+', '-', name).lower()


def _editable(dist: metadata.Distribution) -> bool:
    text = dist.read_text('direct_url.json')
    if not text:
        return False
    info = json.loads(text).get('dir_info', {})
    return bool(info.get('editable', False))


def freeze() -> dict[str, str]:
    """``{canonical name: version}`` of what pip installed in this interpreter's env."""
    pins: dict[str, str] = {}
    for dist in metadata.distributions():
        name = canonical(dist.metadata['Name'] or '')
        installer = (dist.read_text('INSTALLER') or '').strip()
        if not name or installer != 'pip' or name == PROJECT or _editable(dist):
            continue
        if name in pins and pins[name] != dist.version:
            msg = f'{name} is installed twice ({pins[name]}, {dist.version}): fix the venv'
            raise SystemExit(msg)
        pins[name] = dist.version
    return pins


def read_freeze(path: Path) -> tuple[str, dict[str, str]]:
    """The Python version (``X.Y.Z``) and the pins of a ``freeze`` output file."""
    python = ''
    pins: dict[str, str] = {}
    for lineno, raw in enumerate(path.read_text().splitlines(), 1):
        line = raw.strip()
        if line.startswith('# python '):
            python = line.removeprefix('# python ').strip()
        elif line and not line.startswith('#'):
            name, sep, version = line.partition('==')
            if not sep or not version:
                msg = f'{path}:{lineno}: expected name==version, got {line!r}'
                raise SystemExit(msg)
            pins[canonical(name)] = version
    if not re.fullmatch(r'\d+\.\d+\.\d+', python):
        msg = f'{path}: no "# python X.Y.Z" line'
        raise SystemExit(msg)
    return python, pins


def merge(freezes: list[tuple[str, dict[str, str]]]) -> list[str]:
    """Constraint lines: one per package, or one per Python where the versions differ."""
    minor = ['.'.join(python.split('.')[:2]) for python, _ in freezes]
    if len(set(minor)) != len(minor):
        msg = f'two freezes of one Python version: {minor}'
        raise SystemExit(msg)
    names = sorted({name for _, pins in freezes for name in pins})
    lines = []
    for name in names:
        versions = [pins.get(name) for _, pins in freezes]
        if len(set(versions)) == 1:
            lines.append(f'{name}=={versions[0]}')
            continue
        for py, version in zip(minor, versions, strict=True):
            if version is not None:
                lines.append(f'{name}=={version} ; python_version == "{py}"')
    return lines


def main(argv: list[str] | None = None) -> int:
    """Command line: ``freeze`` or ``merge``; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    sub = parser.add_subparsers(dest='command', required=True)
    sub.add_parser('freeze', help='print this environment as "name==version" lines')
    p = sub.add_parser('merge', help='merge freeze files into one constraints file')
    p.add_argument('out', type=Path)
    p.add_argument('freezes', type=Path, nargs='+')
    p.add_argument('--note', action='append', default=[], help='header comment line')
    args = parser.parse_args(argv)
    if args.command == 'freeze':
        v = sys.version_info
        print(f'# python {v.major}.{v.minor}.{v.micro}')
        for name, version in sorted(freeze().items()):
            print(f'{name}=={version}')
        return 0
    freezes = [read_freeze(path) for path in args.freezes]
    header = [f'# {line}' if line else '#' for line in args.note]
    args.out.write_text('\n'.join([*header, *merge(freezes)]) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
