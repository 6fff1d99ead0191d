#!/bin/bash
# SROS2 for the graph (the image's KNEESIM_SECURE=1, ros_ws/entrypoint.sh): a keystore in
# $ROS_SECURITY_KEYSTORE (default /kneesim/keystore), one enclave per process of the graph and,
# for each, the signed permissions of kneesim.ros_tools.sros2_policy's policy, written from the
# contract: each node may publish and subscribe only its own topics. An existing keystore and
# its enclaves are kept (mount one with -v to keep the certificates between runs); the
# permissions are signed again from the current policy.
set -euo pipefail
keystore="${ROS_SECURITY_KEYSTORE:-/kneesim/keystore}"
policy="$keystore/kneesim_policy.xml"
if [ ! -d "$keystore/enclaves" ]; then
    ros2 security create_keystore "$keystore"
fi
python3 -m kneesim.ros_tools.sros2_policy "$policy"
for enclave in $(python3 -m kneesim.ros_tools.sros2_policy --enclaves); do
    if [ ! -d "$keystore/enclaves$enclave" ]; then
        ros2 security create_enclave "$keystore" "$enclave"
    fi
    ros2 security create_permission "$keystore" "$enclave" "$policy"
done
echo "kneesim: SROS2 keystore $keystore, enclaves $(python3 -m kneesim.ros_tools.sros2_policy --enclaves | tr '\n' ' ')" >&2
