#!/usr/bin/env bash
# The main job: set up .venv, then the live demo — the demo LQR publisher and the
# estimator as two processes over real DDS (loopback-only discovery, a private domain id,
# inside a private network namespace when root). Prints each step's intersection
# dimension and the weights against the truth, saves figures/demo_live.png, exits 0.
# Extra arguments go to `python -m sioc_ros.cli.demo` (--steps, --rate, --mode array, ...);
# --robot ur5: the robot demo (robot_planner, Crocoddyl FDDP on a UR5, on joint_states).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. scripts/rosenv.sh
in_netns .venv/bin/python -m sioc_ros.cli.demo "$@"
