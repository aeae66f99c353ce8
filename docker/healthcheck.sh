#!/bin/bash
# Compose's readiness probe of the plant: healthy once the managed node is active, i.e. it has
# configured and activated itself (autostart) and publishes its state at 1 kHz.
#   docker/healthcheck.sh [NODE]     (default /plant; exit 0 when active)
# It asks the node itself (ros2 lifecycle get, service lifecycle/get_state), without the ros2
# daemon, so a probe never leaves a daemon behind and sees the node as soon as it is discovered.
set -eo pipefail
source "$ROS_SETUP"
source /ws/install/setup.bash
state=$(timeout 10 ros2 lifecycle get --no-daemon --spin-time 2 "${1:-/plant}")
[[ $state == active* ]]
