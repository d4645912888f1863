# Source this (". scripts/env.sh") after scripts/bootstrap.sh to use the project in a shell:
# activates .venv, puts the ROS 2 packages and the built workspace on the paths, keeps DDS on
# this machine, and provides `ros2 run` when no real ros2cli is installed.
# ROS_DOMAIN_ID: kept if already set, else 0..99 picked from this shell's PID, so two shells
# (or CI and a developer) do not talk to each other by accident.
_kac_root="$(cd "$(dirname "${BASH_SOURCE[0]:-$0}")/.." && pwd)"
_kac_venv="${KAC_VENV:-$_kac_root/.venv}"
if [ ! -f "$_kac_root/ros2_ws/install/setup.sh" ]; then
  echo "env.sh: workspace not built; run: bash scripts/bootstrap.sh" >&2
  return 1 2>/dev/null || exit 1
fi
. "$_kac_venv/bin/activate"
if ! grep -q -- "--system-site-packages\|include-system-site-packages = true" "$_kac_venv/pyvenv.cfg" 2>/dev/null; then
  # PyPI mode: the wheels' prefix is the venv itself; must precede the overlay (notes).
  export AMENT_PREFIX_PATH="$_kac_venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
  export CMAKE_PREFIX_PATH="$_kac_venv${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
fi
# colcon's setup.sh expects this name for its own root
COLCON_CURRENT_PREFIX="$_kac_root/ros2_ws/install" . "$_kac_root/ros2_ws/install/setup.sh"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( $$ % 100 ))}"
export RCUTILS_COLORIZED_OUTPUT="${RCUTILS_COLORIZED_OUTPUT:-0}"
# small matrices in several processes on two cores: threaded BLAS only adds contention
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}"
# Our `ros2 run` only where no real ros2cli exists: never shadow the real one.
if ! command -v ros2 >/dev/null 2>&1; then
  export PATH="$_kac_root/scripts/bin:$PATH"
fi
unset _kac_root _kac_venv
