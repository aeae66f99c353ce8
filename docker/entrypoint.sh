#!/bin/bash
# Source ROS 2 and the rig's workspace, then run the command (e.g. `ros2 run pneu_plant plant`).
# PATH starts with the venv's bin (Dockerfile), so `python3` is the interpreter the nodes run on.
# ROS_SETUP is the deps stage's: /opt/ros/jazzy/setup.bash, or /dev/null where ROS 2 is the
# venv's wheels (deps-pypi).
set -e
source "$ROS_SETUP"
source /ws/install/setup.bash
exec "$@"
