# Source me (bash): `. scripts/rosenv.sh`, from any directory.
# 1. The venv (scripts/setup.sh: .venv, or SIOC_VENV) goes first on PATH, so `estimator`,
#    `demo_lqr`, `sioc`, `python -m sioc_ros...`, `colcon` are this checkout's.
# 2. The network rule for every ROS process started from here: loopback-only discovery,
#    a private domain id (the same in every shell of this checkout, so nodes started
#    from two terminals meet; set ROS_DOMAIN_ID first to choose it), logs out of ~/.ros
#    (in build/log/ros of the checkout, one directory for every shell).
_sioc_root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
_sioc_venv=${SIOC_VENV:-.venv}
case $_sioc_venv in /*) ;; *) _sioc_venv=$_sioc_root/$_sioc_venv ;; esac
if [ -x "$_sioc_venv/bin/python" ]; then
  export VIRTUAL_ENV=$_sioc_venv
  case ":$PATH:" in
    *":$_sioc_venv/bin:"*) ;;
    *) export PATH=$_sioc_venv/bin:$PATH ;;
  esac
else
  echo "note: no venv at $_sioc_venv yet: run bash scripts/setup.sh" >&2
fi
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$(( $(printf '%s' "$_sioc_root" | cksum | cut -d' ' -f1) % 100 + 101 ))}
# one log directory per checkout (build/ is git-ignored), reused by every shell: nothing
# is left in the system temp dir
export ROS_LOG_DIR=${ROS_LOG_DIR:-$_sioc_root/build/log/ros}
mkdir -p "$ROS_LOG_DIR"
unset _sioc_root _sioc_venv
# Run "$@" inside a private network namespace (root, unshare -n, lo up) when possible.
in_netns() {
  if [ "$(id -u)" = 0 ] && unshare -n true 2>/dev/null; then
    unshare -n bash -c 'ip link set lo up && exec "$@"' bash "$@"
  else
    echo "note: no private network namespace (needs root); using loopback-only discovery" >&2
    "$@"
  fi
}
