"""ros2 launch kneesim_bringup graph.launch.py [subject:=AB1] [task:=treadmill] [mode:=lockstep] ...

The graph of ``kneesim launch``, read from the same definition
(``kneesim.ros_tools.launch.graph_definition``): the same console scripts with the same
command lines (packaged YAML parameters, installed under share/<package>/config,
then the same ``-p`` overrides), the recorder writing ``--output <bag_dir>/kneesim_<subject>_<time>``.
The same supervision rule (``kneesim.ros_tools.launch.exit_action``): impedance_update ending
with 0 ends the run; any other node that exits stops the graph, unless it is named in
``restart:=`` and may still be restarted. The graph stops in ``kneesim launch``'s order
(``kneesim.ros_tools.launch.shutdown_order``): SIGINT to the plant, PLANT_STOP_S later to the
others with the recorder last, SIGTERM and SIGKILL GRACE_S apart for what still runs.
Ctrl-C in a terminal reaches every node at once (they share the terminal's process
group, as in any ros2 launch); the recorder still writes what it has taken.
``compose:=true`` runs plant and fsm_ic as two nodes of one process, as ``kneesim launch --compose``.
"""

from __future__ import annotations

import os

from ament_index_python.packages import get_package_share_directory
from kneesim.ros_tools.launch import (
    FINISH,
    GRACE_S,
    PLANT_STOP_S,
    RESTART,
    bag_path_for,
    exit_action,
    finishers,
    graph_definition,
    parse_restart,
    shutdown_order,
)
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, LogInfo, OpaqueFunction, TimerAction
from launch.events import matches_action
from launch.events.process import ShutdownProcess
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

ARGUMENTS = (
    ("subject", "AB1", "AB1, AB2, TF1, TF2 or a subject YAML"),
    ("task", "treadmill", "treadmill | level_ground"),
    ("seed", "0", "seed of the plant and the policies"),
    ("mode", "lockstep", "lockstep | realtime"),
    ("preset", "seed", "tuner preset of impedance_update and the policy server: seed | calibrated"),
    ("updates", "0", "stop after N impedance updates, 0 = at the trial's end"),
    ("seconds", "0", "stop after this much sim time [s], 0 = no limit"),
    ("record", "true", "record a bag with the project's recorder"),
    ("bag_dir", "bags", "folder of the recorded bags"),
    ("restart", "", "restart these nodes when they crash (comma-separated node names)"),
    ("max_restarts", "5", "restarts per node before giving up"),
    ("compose", "false", "plant and fsm_ic as two nodes of one process, on one executor"),
)


def _graph(context) -> list:
    """The node actions of ``graph_definition`` for the launch arguments, supervised as ``kneesim launch``."""
    arg = {name: LaunchConfiguration(name).perform(context) for name, _, _ in ARGUMENTS}
    record = arg["record"].strip().lower() == "true"
    compose = arg["compose"].strip().lower() == "true"
    specs = graph_definition(arg["subject"], arg["task"], arg["mode"], arg["seed"], arg["updates"],
                             bag_path_for(arg["bag_dir"], arg["subject"]) if record else None, arg["seconds"],
                             arg["preset"], compose)
    finisher = finishers(arg["seconds"])
    if record:
        os.makedirs(arg["bag_dir"], exist_ok=True)
    restart, max_restarts = parse_restart(arg["restart"], compose), int(arg["max_restarts"])
    restarts = {spec.name: 0 for spec in specs}
    running: dict[str, Node] = {}
    stopping: list[str] = []

    def stop_in_order(reason: str) -> list:
        # ShutdownProcess: SIGINT now, SIGTERM after sigterm_timeout, SIGKILL after sigkill_timeout more;
        # a node that has already exited ignores it.
        order = shutdown_order(list(running))
        stop = [EmitEvent(event=ShutdownProcess(process_matcher=matches_action(running[name])))
                for name in order]
        return [LogInfo(msg=f"[launch] {reason}"), stop[0], TimerAction(period=PLANT_STOP_S, actions=stop[1:])]

    def on_exit(spec, event, _context) -> list | None:
        if stopping:
            return None
        rc = event.returncode
        action = exit_action(spec.name, rc, restarts[spec.name], restart, max_restarts, finisher)
        if action == RESTART:
            restarts[spec.name] += 1
            return [LogInfo(msg=f"[launch] node {spec.name} exited with code {rc}; restarting it "
                                f"(restart {restarts[spec.name]} of {max_restarts})"), node(spec)]
        stopping.append(spec.name)
        return stop_in_order(f"{spec.name} finished" if action == FINISH
                             else f"node {spec.name} exited with code {rc}; shutting the graph down")

    def config(package: str) -> str:
        return os.path.join(get_package_share_directory(package), "config")

    def node(spec) -> Node:
        action = Node(package=spec.package, executable=spec.executable, output="screen",
                      arguments=list(spec.arguments), ros_arguments=spec.ros_arguments(config),
                      sigterm_timeout=str(GRACE_S), sigkill_timeout=str(GRACE_S),
                      on_exit=lambda event, ctx: on_exit(spec, event, ctx))
        running[spec.name] = action
        return action

    return [node(spec) for spec in specs]


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=text)
          for name, default, text in ARGUMENTS),
        OpaqueFunction(function=_graph),
    ])
