"""The colcon / Docker path runs the same nodes as the native install.

No ROS image exists here (no Docker engine), so ``ros2 launch`` cannot run;
these tests read the files that path uses (each package's setup.py, the
bringup launch file, the Dockerfile) and compare them with the native
install (pyproject.toml, ``kneesim launch``'s command lines).
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import re
import subprocess
import sys
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from kneesim.ros_tools.launch import (
    FINISH,
    NODE_NAMES,
    RESTART,
    SHUTDOWN,
    exit_action,
    finishers,
    graph_commands,
    graph_definition,
    parse_restart,
    shutdown_order,
)
from kneesim.ros_tools.sros2_policy import (
    ENCLAVES,
    NODE_TOPICS_PUBLISHED,
    NODE_TOPICS_SUBSCRIBED,
    node_permissions,
    policy_xml,
)
from rosbags.typesys.base import Nodetype

from kneesim_core import contract as c

ROOT = Path(__file__).resolve().parents[1]
LAUNCH_FILE = ROOT / "ros_ws/src/kneesim_bringup/launch/graph.launch.py"


def _console_scripts(setup_py: Path) -> dict[str, str]:
    """``name -> module:function`` of the console_scripts a setup.py declares."""
    scripts = {}
    for node in ast.walk(ast.parse(setup_py.read_text())):
        if isinstance(node, ast.keyword) and node.arg == "entry_points":
            for line in ast.literal_eval(node.value).get("console_scripts", []):
                name, target = (part.strip() for part in line.split("="))
                scripts[name] = target
    return scripts


def _launch_imports() -> set[str]:
    """The names the launch file imports from kneesim.ros_tools.launch."""
    return {alias.name for node in ast.walk(ast.parse(LAUNCH_FILE.read_text()))
            if isinstance(node, ast.ImportFrom) and node.module == "kneesim.ros_tools.launch"
            for alias in node.names}


def _pyproject_scripts() -> dict[str, str]:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]


def test_ros2_launch_reads_the_native_graph_definition() -> None:
    """graph.launch.py builds its nodes, supervision and stop order from kneesim.ros_tools.launch's
    definition."""
    shared = {"graph_definition", "exit_action", "finishers", "shutdown_order", "parse_restart", "bag_path_for"}
    assert shared <= _launch_imports()
    tree = ast.parse(LAUNCH_FILE.read_text())
    nodes = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", "") == "Node"]
    assert len(nodes) == 1, "one Node(...) built from each NodeSpec"
    fields = {k.arg: ast.unparse(k.value) for k in nodes[0].keywords}
    assert fields["package"] == "spec.package" and fields["executable"] == "spec.executable"
    assert fields["arguments"] == "list(spec.arguments)"
    assert fields["ros_arguments"] == "spec.ros_arguments(config)"
    # No node, executable or parameter names of its own.
    literals = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)}
    own = set(NODE_NAMES) | set(_pyproject_scripts()) | {"--output", "--bags-dir", "use_sim_time",
                                                          "wait_for_nodes"}
    assert not literals & own


def test_native_command_lines_are_the_graph_definition(tmp_path) -> None:
    """``kneesim launch`` runs each NodeSpec as launch_ros does: executable, arguments, --ros-args."""
    args = argparse.Namespace(subject="AB1", task="treadmill", mode="lockstep", updates=7, seed=3)
    specs = graph_definition("AB1", "treadmill", "lockstep", 3, 7, tmp_path / "bag")
    commands = graph_commands(args, tmp_path / "bag")
    assert [s.name for s in specs] == [n.name for n in commands]
    assert {s.name for s in specs} == set(NODE_NAMES)
    for spec, node in zip(specs, commands, strict=True):
        assert Path(node.argv[0]).name == spec.executable
        assert _pyproject_scripts()[spec.executable].split(".")[0] == spec.package, spec.name
        config = ROOT / "src" / spec.package / spec.package / "config"
        if spec.params_file is not None:
            assert (config / spec.params_file).is_file(), spec.name
        assert node.argv[1:] == [*spec.arguments, "--ros-args", *spec.ros_arguments(config)]
    by_name = {s.name: s for s in specs}
    assert by_name[c.RECORDER_NODE].arguments == ("--output", str(tmp_path / "bag"))
    assert dict(by_name[c.UPDATE_NODE].overrides)["stop_after_updates"] == "7"
    # One clock for every stamp: all on sim time but its source, the plant.
    for spec in specs:
        assert dict(spec.overrides).get("use_sim_time") == (None if spec.name == c.PLANT_NODE else "true")
    assert dict(by_name[c.PLANT_NODE].overrides)["wait_for_nodes"].split(",")[-1] == c.RECORDER_NODE
    assert c.RECORDER_NODE not in {s.name for s in graph_definition("AB1", "treadmill", "lockstep", 0, 0, None)}
    assert "duration_s" not in dict(by_name[c.PLANT_NODE].overrides)
    assert {dict(by_name[n].overrides)["tuner_preset"] for n in (c.UPDATE_NODE, c.POLICY_NODE)} == {"seed"}
    calibrated = graph_definition("AB1", "treadmill", "lockstep", 0, 0, None, preset="calibrated")
    assert {dict(s.overrides).get("tuner_preset") for s in calibrated} == {None, "calibrated"}
    timed = graph_definition("AB1", "treadmill", "lockstep", 0, 0, None, seconds="15")
    assert dict(timed[-1].overrides)["duration_s"] == "15.0" and timed[-1].name == c.PLANT_NODE


def test_composed_pair_is_one_process_keeping_each_node_s_parameters() -> None:
    """``--compose``: plant and fsm_ic in one kneesim-loop-pair process, each with its YAML and overrides."""
    separate = graph_definition("AB1", "treadmill", "realtime", 3, 7, None, seconds="15")
    composed = graph_definition("AB1", "treadmill", "realtime", 3, 7, None, seconds="15", compose=True)
    assert [s.name for s in composed] == [s.name for s in separate if s.name != c.FSM_NODE]
    pair = composed[-1]
    assert pair.name == c.PLANT_NODE
    assert _pyproject_scripts()[pair.executable] == "kneesim.ros_tools.loop_pair:main"
    assert pair.members == tuple(s for s in separate if s.name in (c.FSM_NODE, c.PLANT_NODE))

    def config(package: str) -> Path:
        return ROOT / "src" / package / package / "config"

    expected = []
    for member in pair.members:
        expected += ["--params-file", str(config(member.package) / member.params_file)]
        for name, value in member.overrides:
            expected += ["-p", f"{member.name}:{name}:={value}"]
    assert pair.ros_arguments(config) == expected
    assert f"{c.FSM_NODE}:use_sim_time:=true" in expected and f"{c.PLANT_NODE}:duration_s:=15.0" in expected
    args = argparse.Namespace(subject="AB1", task="treadmill", mode="realtime", updates=7, seed=3, seconds=15.0,
                              compose=True)
    commands = graph_commands(args, None)
    assert [n.name for n in commands] == [s.name for s in composed]
    assert commands[-1].argv[1:] == ["--ros-args", *expected]
    assert parse_restart("plant", compose=True) == {c.PLANT_NODE}
    with pytest.raises(ValueError, match="restart plant"):
        parse_restart("fsm_ic", compose=True)


def test_supervision_rule_and_stop_order() -> None:
    """The rule both launchers apply when a node exits, and the order SIGINT reaches the nodes."""
    restart = frozenset({c.FSM_NODE})
    assert exit_action(c.UPDATE_NODE, 0, 0, restart, 5) == FINISH
    assert exit_action(c.UPDATE_NODE, 1, 0, restart, 5) == SHUTDOWN
    assert exit_action(c.FSM_NODE, 0, 0, restart, 5) == SHUTDOWN  # a clean exit is not a crash
    assert exit_action(c.FSM_NODE, -9, 0, restart, 5) == RESTART
    assert exit_action(c.FSM_NODE, 1, 4, restart, 5) == RESTART
    assert exit_action(c.FSM_NODE, 1, 5, restart, 5) == SHUTDOWN  # out of restarts
    assert exit_action(c.FSM_NODE, 2, 0, restart, 5) == SHUTDOWN  # bad parameters
    for name in (c.PLANT_NODE, c.POLICY_NODE, c.RECORDER_NODE):
        assert exit_action(name, 0, 0, restart, 5) == SHUTDOWN  # every node is required
    # A crashed recorder is restarted even when nobody asked: the experiment goes on (issue 24).
    assert exit_action(c.RECORDER_NODE, -9, 0, frozenset(), 5) == RESTART
    assert exit_action(c.RECORDER_NODE, -9, 5, frozenset(), 5) == SHUTDOWN
    assert exit_action(c.PLANT_NODE, -9, 0, frozenset(), 5) == SHUTDOWN
    # --seconds: the plant ending its sim time is a normal end too, and so is the update node's.
    assert finishers(0) == {c.UPDATE_NODE} and finishers("15") == {c.UPDATE_NODE, c.PLANT_NODE}
    assert exit_action(c.PLANT_NODE, 0, 0, restart, 5, finishers(15)) == FINISH
    assert exit_action(c.UPDATE_NODE, 0, 0, restart, 5, finishers(15)) == FINISH
    assert exit_action(c.PLANT_NODE, 3, 0, restart, 5, finishers(15)) == SHUTDOWN  # a fall
    order = shutdown_order(list(NODE_NAMES)[::-1])
    assert order[0] == c.PLANT_NODE and order[-1] == c.RECORDER_NODE and sorted(order) == sorted(NODE_NAMES)
    assert parse_restart(" fsm_ic, plant,") == {c.FSM_NODE, c.PLANT_NODE}
    with pytest.raises(ValueError, match="unknown node"):
        parse_restart("fsm")


def test_colcon_packages_install_the_console_scripts_of_pyproject() -> None:
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    declared = pyproject["project"]["scripts"]
    built = {}
    for package in pyproject["tool"]["setuptools"]["package-dir"]:  # the top-level packages
        for name, target in _console_scripts(ROOT / "src" / package / "setup.py").items():
            assert target.split(".")[0] == package, f"{package}/setup.py installs {name} from {target}"
            built[name] = target
    assert built == declared


def test_docker_image_launches_the_bringup_graph() -> None:
    commands = [line for line in (ROOT / "Dockerfile").read_text().splitlines() if line.startswith("CMD ")]
    assert len(commands) == 1
    assert json.loads(commands[0][4:])[:4] == ["ros2", "launch", "kneesim_bringup", "graph.launch.py"]
    package_xml = (ROOT / "ros_ws/src/kneesim_bringup/package.xml").read_text()
    assert "<name>kneesim_bringup</name>" in package_xml


def test_docker_pip_installs_over_the_apt_packages_and_drl_is_a_build_argument() -> None:
    dockerfile = (ROOT / "Dockerfile").read_text()
    assert "ARG DRL=0" in dockerfile
    pip = next(line for line in dockerfile.splitlines() if "pip3 install" in line)
    assert "--ignore-installed" in pip and "--break-system-packages" in pip
    assert "['optional-dependencies']['drl']" in dockerfile and "${DRL}" in dockerfile
    assert "['optional-dependencies']['ros-wheels']" not in dockerfile  # the image's own ROS, not the wheels


def test_readme_second_containers_share_the_host_ipc() -> None:
    """Fast DDS between containers on --net=host: shared-memory transport needs --ipc=host as well."""
    examples = [line for line in (ROOT / "README.md").read_text().splitlines() if "docker run" in line]
    assert examples
    for line in examples:
        if "--net=host" in line:
            assert "--ipc=host" in line, line


def _field_type(store, msgtype: str, path: list[str]) -> tuple[Nodetype, object]:
    """The typestore's node at ``path`` in ``msgtype``: fields, with [i] indexing arrays."""
    node: tuple[Nodetype, object] = (Nodetype.NAME, msgtype)
    for part in path:
        name, _, index = part.partition("[")
        assert node[0] == Nodetype.NAME, f"{part}: not a message field"
        fields = dict(store.fielddefs[node[1]][1])
        assert name in fields, f"{node[1]} has no field {name}"
        node = fields[name]
        if index:
            assert node[0] in (Nodetype.ARRAY, Nodetype.SEQUENCE), f"{name} is not an array"
            node = node[1][0]
    return node


def test_foxglove_layout_shows_the_contract_topics() -> None:
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    layout = json.loads((ROOT / "docs/foxglove/kneesim_layout.json").read_text())
    types = {t.name: t.type for t in c.TOPICS}
    shown = set()
    for panel, config in layout["configById"].items():
        paths = [p["value"] for p in config.get("paths", [])] + ([config["topicPath"]] if "topicPath" in config
                                                                 else [])
        assert paths, panel
        for value in paths:
            topic, *fields = value.split(".")
            assert topic in types, f"{panel}: {topic} is not a topic of the graph"
            shown.add(topic)
            if fields:
                kind, _ = _field_type(store, types[topic], fields)
                assert kind == Nodetype.BASE, f"{panel}: {value} is not a plottable value"
    assert {c.JOINT_STATE.name, c.TORQUE_COMMAND.name, c.PYLON_WRENCH.name, c.PHASE.name, c.IMPEDANCE.name,
            c.TUNER_UPDATE.name} <= shown

    def leaves(node) -> set[str]:
        return {node} if isinstance(node, str) else leaves(node["first"]) | leaves(node["second"])

    assert leaves(layout["layout"]) == set(layout["configById"])


def test_readme_contract_table_is_the_contracts() -> None:
    """The README's topic table is ``python -m kneesim_core.contract --markdown``, never a hand copy."""
    assert c.markdown_table() in (ROOT / "README.md").read_text()


_NODE_MODULES = {c.PLANT_NODE: "gait_sim/gait_sim/plant_node.py",
                 c.FSM_NODE: "knee_fsm_ic/knee_fsm_ic/fsm_node.py",
                 c.UPDATE_NODE: "pice_tuner/pice_tuner/update_node.py",
                 c.POLICY_NODE: "pice_tuner/pice_tuner/policy_server_node.py"}


def test_sros2_policy_gives_each_node_exactly_the_topics_its_code_uses() -> None:
    """Issue 24, item 6: the enclaves' permissions, from the contract's routes, are what the nodes do.

    Read from each node module: the topics it publishes (``publisher(self, c.X)``) and subscribes
    (``subscription(self, c.X, ...)``); every node publishes /diagnostics (node_support's
    Diagnostics) and, but the plant, takes /clock (use_sim_time); the recorder takes every topic.
    """
    permissions = node_permissions()
    for node, module in _NODE_MODULES.items():
        source = (ROOT / "src" / module).read_text()
        used = {kind: {getattr(c, name).name for name in re.findall(pattern, source)}
                for kind, pattern in (("publish", r"\bpublisher\(self, c\.([A-Z_]+)\)"),
                                      ("subscribe", r"\bsubscription\(self, c\.([A-Z_]+),"))}
        used["publish"] |= {c.DIAGNOSTICS.name, *NODE_TOPICS_PUBLISHED}
        used["subscribe"] |= {*NODE_TOPICS_SUBSCRIBED, *([c.CLOCK.name] if node != c.PLANT_NODE else [])}
        assert used["publish"] == permissions[node]["publish"], node
        assert used["subscribe"] == permissions[node]["subscribe"], node
    recorder = permissions[c.RECORDER_NODE]
    assert recorder["subscribe"] == {t.name for t in c.TOPICS} | set(NODE_TOPICS_SUBSCRIBED)
    assert recorder["publish"] == {c.DIAGNOSTICS.name, *NODE_TOPICS_PUBLISHED}
    # The policy file says the same, per enclave and node; the composed pair holds both profiles.
    policy = ET.fromstring(policy_xml())
    assert policy.get("version") == "0.2.0"
    for enclave in policy.iter("enclave"):
        profiles = enclave.findall("profiles/profile")
        assert [p.get("node") for p in profiles] == list(ENCLAVES[enclave.get("path")])
        for profile in profiles:
            for kind in ("publish", "subscribe"):
                listed = [t.text for group in profile.findall(f"topics[@{kind}='ALLOW']") for t in group]
                assert set(listed) == permissions[profile.get("node")][kind]
    assert {e.get("path") for e in policy.iter("enclave")} == set(ENCLAVES)


def test_sros2_keystore_script_makes_every_enclave_with_the_policy(tmp_path, monkeypatch) -> None:
    """ros_ws/sros2_keystore.sh, run against a ros2 that logs its calls (no sros2 here)."""
    script, entrypoint = ROOT / "ros_ws/sros2_keystore.sh", ROOT / "ros_ws/entrypoint.sh"
    for shell in (script, entrypoint):
        subprocess.run(["bash", "-n", str(shell)], check=True)
    fake = tmp_path / "bin"
    fake.mkdir()
    (fake / "ros2").write_text('#!/bin/bash\necho "$*" >> "$ROS2_CALLS"\n'
                               '[ "$2" = create_keystore ] && mkdir -p "$3/enclaves"\n'
                               '[ "$2" = create_enclave ] && mkdir -p "$3/enclaves$4"\nexit 0\n')
    (fake / "ros2").chmod(0o755)
    (fake / "python3").write_text(f'#!/bin/bash\nexec {sys.executable} "$@"\n')  # the venv's, with kneesim
    (fake / "python3").chmod(0o755)
    keystore, calls = tmp_path / "keystore", tmp_path / "calls"
    env = {**os.environ, "PATH": f"{fake}:{os.environ['PATH']}", "ROS_SECURITY_KEYSTORE": str(keystore),
           "ROS2_CALLS": str(calls)}
    for _ in range(2):  # the second run keeps the keystore and enclaves, signs the permissions again
        subprocess.run(["bash", str(script)], env=env, check=True, capture_output=True, timeout=60)
    policy = keystore / "kneesim_policy.xml"
    assert policy.read_text() == policy_xml()
    lines = calls.read_text().splitlines()
    assert lines.count(f"security create_keystore {keystore}") == 1
    for enclave in ENCLAVES:
        assert lines.count(f"security create_enclave {keystore} {enclave}") == 1
        assert lines.count(f"security create_permission {keystore} {enclave} {policy}") == 2
    text = entrypoint.read_text()
    assert 'KNEESIM_SECURE:-0}" = 1' in text and "ros_ws/sros2_keystore.sh" in text
    assert "ROS_SECURITY_ENABLE=true" in text and "ROS_SECURITY_STRATEGY=Enforce" in text


@pytest.mark.parametrize("compose", [False, True])
def test_secure_mode_starts_each_process_in_its_enclave(tmp_path, monkeypatch, compose: bool) -> None:
    specs = graph_definition("AB1", "treadmill", "lockstep", 0, 0, tmp_path / "bag", compose=compose)
    assert not [s for s in specs if "--enclave" in s.ros_arguments(tmp_path)]  # natively: no enclave
    monkeypatch.setenv("KNEESIM_SECURE", "1")
    for spec in specs:
        argv = spec.ros_arguments(tmp_path)
        enclave = argv[argv.index("--enclave") + 1]
        assert set(ENCLAVES[enclave]) == {m.name for m in (spec.members or (spec,))}
