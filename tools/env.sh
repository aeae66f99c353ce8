# Source this file (bash) for the host's ROS 2 environment: the venv with the ROS 2 Jazzy wheels,
# colcon's install of ros2_ws, and tools/bin/ros2, a stand-in for `ros2 run` (ros2cli is not on PyPI).
_pneu_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$_pneu_root/.venv/bin/activate"
# The wheels install their ament index under the venv prefix.
export AMENT_PREFIX_PATH="$_pneu_root/.venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
# Nothing of this rig needs to leave the machine.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
source "$_pneu_root/ros2_ws/install/setup.bash"
export PATH="$_pneu_root/tools/bin:$PATH"
# A killed node leaves the graph within the 5 s lease this profile sets (the default is 20 s).
export FASTRTPS_DEFAULT_PROFILES_FILE="${FASTRTPS_DEFAULT_PROFILES_FILE:-$_pneu_root/src/pneu_runtime/config/fastdds.xml}"
unset _pneu_root
