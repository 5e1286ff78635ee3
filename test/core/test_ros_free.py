"""sioc_core stays ROS-free: importing every module pulls in no rclpy, rosbags, matplotlib, dask."""

from __future__ import annotations

import pkgutil
import subprocess
import sys
from pathlib import Path

import sioc_core


def test_core_never_imports_ros() -> None:
    modules = [f'sioc_core.{m.name}' for m in pkgutil.iter_modules(sioc_core.__path__)]
    assert 'sioc_core.sioc' in modules and len(modules) >= 8
    code = ('import importlib, sys\n'
            f'for m in {modules!r}: importlib.import_module(m)\n'
            "bad = [m for m in ('rclpy', 'rosbags', 'matplotlib', 'sioc_ros', 'dask',"
            " 'distributed', 'pyarrow')"
            ' if m in sys.modules]\n'
            'print(bad)\n')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True, timeout=120)
    assert out.stdout.strip() == '[]', out.stdout + out.stderr


def test_core_sources_have_no_ros_imports() -> None:
    root = Path(sioc_core.__file__).parent
    for path in root.glob('*.py'):
        text = path.read_text()
        for word in ('import rclpy', 'from rclpy', 'import rosbags', 'from rosbags',
                     'import dask', 'from dask', 'import distributed', 'from distributed',
                     'import pyarrow', 'from pyarrow'):
            assert word not in text, f'{path.name}: {word}'
