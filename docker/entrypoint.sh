#!/usr/bin/env bash
# Source ROS 2 Jazzy and the colcon workspace, then run the command (default: the demo).
set -e
source /opt/ros/jazzy/setup.bash
source /icl/ros_ws/install/setup.bash
exec "$@"
