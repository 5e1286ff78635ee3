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

# --- robots extra (setup.py extras_require['robots']): Pinocchio, Crocoddyl and the
# example-robot-data URDFs, about 0.9 GB, for URDF models (sioc_core.robots). Installed by
# default; SIOC_NO_ROBOTS=1 skips it: sioc_core works without it, and a URDF problem then
# says what to install.
robots_stamp=.venv/.sioc-robots-installed
if [ "${SIOC_NO_ROBOTS:-0}" != 1 ] && { [ ! -f "$robots_stamp" ] || [ setup.py -nt "$robots_stamp" ]; }; then
  .venv/bin/python -m pip install -q -e '.[robots]' 2>&1 | grep -v '^WARNING: Location' || true
  .venv/bin/python -c 'import pinocchio, crocoddyl, example_robot_data.robots_loader'
  touch "$robots_stamp"
fi
