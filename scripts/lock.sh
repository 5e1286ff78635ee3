#!/usr/bin/env bash
# Refresh constraints.txt, the lock scripts/setup.sh installs through.
#   bash scripts/lock.sh                      # Pythons 3.11 and 3.12 (LOCK_PYTHONS="3.11 3.12")
# For each Python, in order, a fresh venv under .lock/ made by scripts/setup.sh (robots
# extra included): the first resolves unpinned (the newest releases), each later one
# installs the first one's versions; only where no common release installs does that
# Python resolve on its own (its pins then carry a python_version marker). Then the whole
# test suite (scripts/test.sh, network rule) and a freeze. constraints.txt is written only
# when every Python passed. About 10 min per Python here (2 shared cores); network needed
# for the installs.
set -euo pipefail
cd "$(dirname "$0")/.."
VERSIONS=${LOCK_PYTHONS:-3.11 3.12}
unset SIOC_NO_ROBOTS SIOC_NO_FLEET  # the lock covers the robots and fleet extras too
WORK=.lock

find_python() {  # an interpreter of version $1 (X.Y): pythonX.Y on PATH, else pyenv's
  local cand
  for cand in "python$1" "${PYENV_ROOT:-$HOME/.pyenv}"/versions/"$1".*/bin/"python$1"; do
    if "$cand" -c 'import sys; assert "%d.%d" % sys.version_info[:2] == sys.argv[1]' "$1" \
         >/dev/null 2>&1; then
      command -v "$cand"
      return 0
    fi
  done
  echo "error: no Python $1 found (PATH, pyenv)" >&2
  return 1
}

rm -rf "$WORK"
mkdir -p "$WORK"
first=
notes=()
for v in $VERSIONS; do
  py=$(find_python "$v")
  venv=$WORK/venv$v
  export PYTHON=$py SIOC_VENV=$venv
  log=$WORK/setup-$v.log
  if [ -z "$first" ]; then
    how="resolved unpinned"
    SIOC_CONSTRAINTS='' bash scripts/setup.sh
  elif SIOC_CONSTRAINTS=$WORK/freeze-$first.txt bash scripts/setup.sh >"$log" 2>&1; then
    how="the versions of Python $first"
  else
    echo "note: Python $v cannot install the versions of Python $first ($log); resolving" >&2
    how="resolved unpinned (no common release with Python $first)"
    rm -rf "$venv"
    SIOC_CONSTRAINTS='' bash scripts/setup.sh
  fi
  # the suite, as scripts/test.sh runs it (the stamp of setup.sh is fresh: no reinstall).
  # Tests that fail are run once more on their own: a failure that repeats stops the lock;
  # one that passes then (a timing flake on a loaded machine) is named in the header.
  start=$(date +%s)
  rc=0
  SIOC_CONSTRAINTS='' bash scripts/test.sh -q -p no:cacheprovider 2>&1 \
    | tee "$WORK/test-$v.log" || rc=$?
  secs=$(( $(date +%s) - start ))
  summary=$(grep -E '[0-9]+ (passed|failed)' "$WORK/test-$v.log" | tail -1 \
            | sed -E 's/^=+ //; s/ =+$//')
  if [ "$rc" != 0 ]; then
    mapfile -t failed < <(sed -nE 's/^(FAILED|ERROR) ([^ ]+).*/\2/p' "$WORK/test-$v.log")
    if [ "${#failed[@]}" = 0 ]; then
      echo "error: the suite failed on Python $v ($WORK/test-$v.log)" >&2
      exit 1
    fi
    echo "note: Python $v: ${#failed[@]} failed; running them once more" >&2
    SIOC_CONSTRAINTS='' bash scripts/test.sh -q -p no:cacheprovider "${failed[@]}" 2>&1 \
      | tee "$WORK/rerun-$v.log"
    summary="$summary; passed when run again: ${failed[*]}"
  fi
  "$venv/bin/python" scripts/lockfile.py freeze >"$WORK/freeze-$v.txt"
  full=$(head -1 "$WORK/freeze-$v.txt" | sed 's/^# python //')
  notes+=("  Python $full: $how; suite: $summary (wall ${secs} s)")
  first=${first:-$v}
done

python3 scripts/lockfile.py merge constraints.txt "$WORK"/freeze-*.txt \
  --note 'constraints.txt, the lock: every package scripts/setup.sh installs (the ROS 2 Jazzy' \
  --note 'wheels and all their dependencies) with the robots extra (pin, crocoddyl,' \
  --note 'example-robot-data) and the fleet extra (dask, distributed, pyarrow, bokeh).' \
  --note 'Installed with `bash scripts/setup.sh`' \
  --note '(pip install -c constraints.txt ...); refreshed with `bash scripts/lock.sh` (never by' \
  --note 'hand). One file for every Python below: a version that differs between them would' \
  --note 'carry a python_version marker.' \
  --note "Resolved $(date -u +%Y-%m-%d) on $(uname -sm); the whole test suite passed on:" \
  "${notes[@]/#/--note=}"
echo "wrote constraints.txt ($(grep -vc '^#' constraints.txt) pins)"
printf '%s\n' "${notes[@]}"
