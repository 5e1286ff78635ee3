#!/usr/bin/env bash
# Create .venv at the repo root and install sioc_ros with everything it needs (idempotent).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
stamp=.venv/.sioc-installed
if [ ! -f "$stamp" ] || [ setup.py -nt "$stamp" ] || [ scripts/setup.sh -nt "$stamp" ]; then
  .venv/bin/python -m pip install -q --upgrade pip 2>&1 | grep -v '^WARNING: Location' || true
  # ROS 2 Jazzy from pip wheels (see README): rclpy, the message packages, Fast DDS.
  .venv/bin/python -m pip install -q \
      ros-jazzy-rclpy ros-jazzy-common-interfaces ros-jazzy-rmw-fastrtps-cpp \
      numpy scipy control PyYAML matplotlib rosbags \
      pytest hypothesis ruff mypy colcon-common-extensions 2>&1 | grep -v '^WARNING: Location' || true
  .venv/bin/python -m pip install -q -e . 2>&1 | grep -v '^WARNING: Location' || true
  .venv/bin/python -c 'import rclpy, sioc_core, sioc_ros, control, rosbags, matplotlib'
  touch "$stamp"
fi
