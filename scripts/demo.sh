#!/usr/bin/env bash
# The main job: set up the venv, then the live demo — the demo LQR publisher and the
# estimator as two processes over real DDS (loopback-only discovery, a private domain id,
# inside a private network namespace when root). Prints each step's intersection
# dimension and the weights against the truth, saves figures/demo_live.png, exits 0.
#   --no-netns   run outside the private namespace (still loopback-only discovery), so
#                your own ROS tools on this machine, with the printed ROS_DOMAIN_ID and
#                ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, can watch /sioc_demo/*.
# Other arguments go to `python -m sioc_ros.cli.demo` (--steps, --rate, --mode array, ...).
set -euo pipefail
cd "$(dirname "$0")/.."
netns=1
args=()
for arg in "$@"; do
  case $arg in
    --no-netns) netns=0 ;;
    -h|--help)
      echo "scripts/demo.sh [--no-netns] [demo options]: --no-netns runs the demo outside"
      echo "the private network namespace (loopback-only discovery), to watch it."
      args+=("$arg") ;;
    *) args+=("$arg") ;;
  esac
done
bash scripts/setup.sh
. scripts/rosenv.sh
py=${SIOC_VENV:-.venv}/bin/python
if [ "$netns" = 1 ]; then
  in_netns "$py" -m sioc_ros.cli.demo "${args[@]}"
else
  echo "demo: no private network namespace (--no-netns); loopback-only discovery," \
       "ROS_DOMAIN_ID=$ROS_DOMAIN_ID. Watch it from another shell of this machine:" >&2
  echo "  export ROS_DOMAIN_ID=$ROS_DOMAIN_ID ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST" >&2
  echo "  ros2 topic echo /sioc_demo/sioc_estimator/intersection_dim" >&2
  echo "  (without ros2cli: . scripts/rosenv.sh; sioc bag record rec --topics /sioc_demo/sioc_estimator/weights)" >&2
  exec "$py" -m sioc_ros.cli.demo "${args[@]}"
fi
