#!/usr/bin/env bash
# Run a command in the built workspace's environment:
#   ./env.sh python -m sinus_bringup.scenario --scenario normal --out bags/run1
# Uses ROS 2 Jazzy from /opt/ros/jazzy when present, else the ROS wheels in .venv.
set -e
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
if [ ! -x "$here/.venv/bin/python" ] || [ ! -f "$here/install/setup.bash" ]; then
  echo "env.sh: the workspace is not built yet; run 'make build' in $here first." >&2
  exit 2
fi
set +u
if [ -f /opt/ros/jazzy/setup.bash ]; then
  # shellcheck disable=SC1091
  source /opt/ros/jazzy/setup.bash
fi
# shellcheck disable=SC1091
source "$here/.venv/bin/activate"
# colcon's install/setup.bash appends each package's PYTHONPATH, AMENT_PREFIX_PATH and PATH.
COLCON_CURRENT_PREFIX="$here/install"
# shellcheck disable=SC1091
source "$here/install/setup.bash"
# Log files of nodes go beside the workspace, not into $HOME.
export ROS_LOG_DIR="${ROS_LOG_DIR:-$here/log/ros}"
export SINUS_WS="$here"
# numba's compiled kernels (the plant's step, the diagnosis core, the control laws) are
# cached inside the workspace, not $HOME.
export NUMBA_CACHE_DIR="${NUMBA_CACHE_DIR:-$here/build/numba_cache}"
# Faster DDS discovery (a participant announcement every 0.25 s instead of 3 s): new
# nodes, intruders included, are matched and named within a fraction of a second.
# An explicit choice of the caller is kept.
if [ -z "${FASTRTPS_DEFAULT_PROFILES_FILE:-}" ] && [ -z "${FASTDDS_DEFAULT_PROFILES_FILE:-}" ]; then
  export FASTRTPS_DEFAULT_PROFILES_FILE="$here/install/sinus_bringup/share/sinus_bringup/config/fastdds_discovery.xml"
fi
if [ $# -eq 0 ]; then
  echo "usage: ./env.sh CMD [ARGS...]" >&2
  exit 2
fi
exec "$@"
