#!/usr/bin/env bash
# Source ROS 2 Jazzy and the colcon workspace, then run the command (default: the demo).
#
# Discovery is set when the container starts, not baked into the image:
#   ROS_AUTOMATIC_DISCOVERY_RANGE  default SUBNET: the container has a network of its own, so
#       LOCALHOST would reach nothing outside it. On Docker's default bridge network SUBNET reaches
#       the other containers of that network (and the host through the bridge); with
#       `--network host` it reaches the host's whole LAN: an open domain (docs/security.md), so
#       there pass -e ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (the host's own nodes only) or
#       enforce SROS2. The sim and policy nodes warn at start while the domain is open.
#   ROS_DOMAIN_ID                  default 0; ROS_STATIC_PEERS is passed through as given.
set -e
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-SUBNET}"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-0}"
source /opt/ros/jazzy/setup.bash
source /icl/ros_ws/install/setup.bash
exec "$@"
