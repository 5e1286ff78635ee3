#!/usr/bin/env python3
"""``ros2 launch FILE k:=v ...`` without ros2cli: launch's own LaunchService (test helper).

Run as ``python test/launch_runner.py FILE [name:=value ...]`` with launch, launch_xml and
launch_ros importable (their Jazzy sources installed into a scratch directory on
``PYTHONPATH``: see test_launch.py). Exits with the LaunchService's return code.
"""

from __future__ import annotations

import sys

from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import AnyLaunchDescriptionSource

from launch import LaunchDescription, LaunchService


def main(argv: list[str]) -> int:
    path, *pairs = argv
    args = [tuple(p.split(':=', 1)) for p in pairs]
    service = LaunchService(argv=argv)
    service.include_launch_description(LaunchDescription([IncludeLaunchDescription(
        AnyLaunchDescriptionSource(path), launch_arguments=args)]))
    return service.run()


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
