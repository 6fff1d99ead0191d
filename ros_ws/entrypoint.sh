#!/bin/bash
# Docker entry point: the ROS environment and the kneesim workspace, then the command.
set -e
source /opt/ros/jazzy/setup.bash
source /kneesim/ros_ws/install/setup.bash
exec "$@"
