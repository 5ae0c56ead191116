#!/usr/bin/env bash
# Source ROS 2 Jazzy and the workspace, then run the command (default: train).
set -e
source /opt/ros/jazzy/setup.bash
source /pripg/ros_ws/install/setup.bash
exec "$@"
