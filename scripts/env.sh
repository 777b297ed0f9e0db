# Source this file (bash):  source scripts/env.sh
# Puts the workspace's .venv (ROS 2 Jazzy from wheels) and the colcon install
# space on this shell. scripts/setup.sh must have run once.

# Remember the caller's -e/-u (restored at the end); colcon's and venv's
# scripts are not written for set -u.
_ucika_saved_flags="$-"
set +eu
_ucika_restore_flags() {
    case "$_ucika_saved_flags" in *e*) set -e ;; esac
    case "$_ucika_saved_flags" in *u*) set -u ;; esac
    unset _ucika_saved_flags
    unset -f _ucika_restore_flags
}

UCIKA_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export UCIKA_ROOT

if [ ! -x "$UCIKA_ROOT/.venv/bin/python" ]; then
    echo "scripts/env.sh: $UCIKA_ROOT/.venv is missing; run scripts/setup.sh first" >&2
    _ucika_restore_flags
    return 1 2>/dev/null || exit 1
fi

# shellcheck disable=SC1091
VIRTUAL_ENV_DISABLE_PROMPT="${VIRTUAL_ENV_DISABLE_PROMPT:-1}" source "$UCIKA_ROOT/.venv/bin/activate"

# _ucika_prepend VAR DIR: put DIR first in the colon list VAR, once.
_ucika_prepend() {
    local var="$1" dir="$2" cur
    cur="${!var:-}"
    cur=":${cur}:"
    cur="${cur//:${dir}:/:}"
    cur="${cur#:}"; cur="${cur%:}"
    if [ -n "$cur" ]; then export "$var=$dir:$cur"; else export "$var=$dir"; fi
}

# The ros-wheels-bootstrapper .pth re-execs every Python process of the venv
# with these library dirs on LD_LIBRARY_PATH unless the guard variable is set.
# Set both here so processes start once, with a deterministic library path.
for _ucika_dir in "$VIRTUAL_ENV"/lib/python3.*/site-packages/ros_*.libs; do
    [ -d "$_ucika_dir" ] && _ucika_prepend LD_LIBRARY_PATH "$_ucika_dir"
done
_ucika_prepend LD_LIBRARY_PATH "$VIRTUAL_ENV/lib"
export _ROS_WHEELS_BOOTSTRAP_COMPLETE=1

# The wheels install a ROS prefix (share/<pkg>, share/ament_index) into the venv.
_ucika_prepend AMENT_PREFIX_PATH "$VIRTUAL_ENV"
_ucika_prepend CMAKE_PREFIX_PATH "$VIRTUAL_ENV"
export ROS_DISTRO="${ROS_DISTRO:-jazzy}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
# Keep discovery on this machine unless the caller chose otherwise
# (docker/compose.yaml sets SUBNET).
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"

# The colcon install space: ucika_msgs, ucika_sim, ucika_optimiser.
if [ -f "$UCIKA_ROOT/install/local_setup.bash" ]; then
    # shellcheck disable=SC1091
    source "$UCIKA_ROOT/install/local_setup.bash"
    # The ucika-* commands by name (setup.sh links them into install/bin). The node executables
    # stay off PATH: bare names like `simulator` or `foxglove_bridge` would shadow other packages';
    # they run as `ros2 run` runs them, from install/<package>/lib/<package>/.
    case ":$PATH:" in
        *":$UCIKA_ROOT/install/bin:"*) ;;
        *) export PATH="$PATH:$UCIKA_ROOT/install/bin" ;;
    esac
fi

unset _ucika_dir
unset -f _ucika_prepend
_ucika_restore_flags
