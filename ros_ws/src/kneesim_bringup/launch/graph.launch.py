"""ros2 launch kneesim_bringup graph.launch.py [subject:=AB1] [task:=treadmill] [mode:=lockstep] ...

The same graph as the native ``kneesim launch``: the same console scripts, each
node reading its packaged YAML parameters (installed under share/<package>/config),
with subject, task, seed, mode and the tuner preset overridden from the launch arguments.
Recording uses the project's recorder (rosbag2 MCAP under ``bag_dir``); inside
the image ``ros2 bag record`` works as well.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.conditions import IfCondition
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node


def _params(package: str, name: str) -> str:
    return os.path.join(get_package_share_directory(package), "config", name)


def generate_launch_description() -> LaunchDescription:
    subject, task = LaunchConfiguration("subject"), LaunchConfiguration("task")
    seed, mode = LaunchConfiguration("seed"), LaunchConfiguration("mode")
    preset = LaunchConfiguration("preset")
    sim_time = {"use_sim_time": True}
    # The plant's first step waits for every other node, the recorder too when it records,
    # so that no node misses the start of the run.
    waited = PythonExpression(["'fsm_ic,impedance_update,pice_policy_server' + (',recorder' if '",
                               LaunchConfiguration("record"), "'.lower() == 'true' else '')"])
    plant = Node(
        package="gait_sim", executable="kneesim-plant", name="plant", output="screen",
        parameters=[_params("gait_sim", "plant_node.yaml"),
                    {"subject": subject, "task": task, "seed": seed, "mode": mode, "wait_for_nodes": waited}],
    )
    fsm = Node(
        package="knee_fsm_ic", executable="kneesim-fsm-ic", name="fsm_ic", output="screen",
        parameters=[_params("knee_fsm_ic", "fsm_node.yaml"), {"subject": subject, "mode": mode}, sim_time],
    )
    update = Node(
        package="pice_tuner", executable="kneesim-impedance-update", name="impedance_update",
        output="screen",
        parameters=[_params("pice_tuner", "update_node.yaml"),
                    {"task": task, "stop_after_updates": LaunchConfiguration("updates"),
                     "tuner_preset": preset}, sim_time],
    )
    policy = Node(
        package="pice_tuner", executable="kneesim-policy-server", name="pice_policy_server",
        output="screen",
        parameters=[_params("pice_tuner", "policy_server_node.yaml"), {"seed": seed, "tuner_preset": preset}],
    )
    recorder = Node(
        package="kneesim", executable="kneesim-recorder", name="recorder", output="screen",
        arguments=["--bags-dir", LaunchConfiguration("bag_dir")],
        condition=IfCondition(LaunchConfiguration("record")),
    )
    return LaunchDescription([
        DeclareLaunchArgument("subject", default_value="AB1", description="AB1, AB2, TF1, TF2"),
        DeclareLaunchArgument("task", default_value="treadmill", description="treadmill | level_ground"),
        DeclareLaunchArgument("seed", default_value="0"),
        DeclareLaunchArgument("mode", default_value="lockstep", description="lockstep | realtime"),
        DeclareLaunchArgument("preset", default_value="seed", description="tuner preset: seed | calibrated"),
        DeclareLaunchArgument("updates", default_value="0", description="stop after N updates, 0 = trial end"),
        DeclareLaunchArgument("record", default_value="true"),
        DeclareLaunchArgument("bag_dir", default_value="bags"),
        recorder, plant, fsm, update, policy,
        # The run ends when the impedance-update node ends (cap, success or --updates).
        RegisterEventHandler(OnProcessExit(target_action=update, on_exit=[EmitEvent(event=Shutdown())])),
    ])
