#!/usr/bin/env bash
# Make ros2 launch's Python packages importable for the launch tests (test/test_launch.py),
# which launch/launch_ros are not on the package registry as Jazzy wheels:
#   bash scripts/launch_env.sh LAUNCH_SRC LAUNCH_ROS_SRC
# LAUNCH_SRC and LAUNCH_ROS_SRC are checkouts of the jazzy branches of ros2/launch and
# ros2/launch_ros; scripts/setup.sh runs it with the vendored ones (third_party/). Installs launch, launch_xml, launch_yaml, launch_ros (and
# osrf_pycommon from the registry) into build/launch with their entry points and ament
# index entries, plus a stub of composition_interfaces (only named by launch_ros; the
# tests start no composable node). The tests find build/launch (or SIOC_LAUNCH_PATH).
set -euo pipefail
cd "$(dirname "$0")/.."
src=${1:?usage: launch_env.sh LAUNCH_SRC LAUNCH_ROS_SRC}
ros_src=${2:?usage: launch_env.sh LAUNCH_SRC LAUNCH_ROS_SRC}
out=build/launch
rm -rf "$out"
mkdir -p "$out"
PYTHONWARNINGS=ignore "${SIOC_VENV:-.venv}/bin/python" -m pip install -q --no-deps \
    --no-build-isolation --target "$out" "$src/launch" "$src/launch_xml" "$src/launch_yaml" \
    "$ros_src/launch_ros" osrf-pycommon==2.0.2 2>&1 | grep -v '^WARNING: Location' || true
mkdir -p "$out/composition_interfaces/srv"
: >"$out/composition_interfaces/__init__.py"
cat >"$out/composition_interfaces/srv/__init__.py" <<'PY'
"""Stub of composition_interfaces: launch_ros names these types; no composable node here."""


class _Srv:
    class Request:
        pass

    class Response:
        pass


LoadNode = UnloadNode = ListNodes = _Srv
PY
echo "launch packages in $out"
