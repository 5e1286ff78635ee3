#!/usr/bin/env bash
# Set up the venv (scripts/setup.sh: .venv, or SIOC_VENV) and run the whole test suite;
# ROS tests run inside a private network namespace. Extra arguments go to pytest. Fails
# if no test ran.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. scripts/rosenv.sh
set +e
in_netns "${SIOC_VENV:-.venv}/bin/python" -m pytest "$@"
rc=$?
set -e
if [ "$rc" = 5 ]; then
  echo "error: pytest collected no tests" >&2
  exit 1
fi
exit "$rc"
