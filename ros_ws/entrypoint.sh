#!/bin/bash
# Docker entry point: the ROS environment and the kneesim workspace, then the command.
# KNEESIM_SECURE=1: SROS2 enforced, each node in its own enclave with only its topics
# (ros_ws/sros2_keystore.sh makes the keystore; the launchers pass --enclave).
set -e
source /opt/ros/jazzy/setup.bash
source /kneesim/ros_ws/install/setup.bash
if [ "${KNEESIM_SECURE:-0}" = 1 ]; then
    export ROS_SECURITY_KEYSTORE="${ROS_SECURITY_KEYSTORE:-/kneesim/keystore}"
    /kneesim/ros_ws/sros2_keystore.sh
    export ROS_SECURITY_ENABLE=true ROS_SECURITY_STRATEGY=Enforce
fi
exec "$@"
