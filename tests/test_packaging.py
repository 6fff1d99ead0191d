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
import tomllib
from pathlib import Path

from kneesim.launch import NODE_NAMES, graph_commands

from gait_sim import contract as c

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


def _launch_nodes() -> dict[str, dict]:
    """Per node name in the launch file: package, executable, parameter file, parameter names."""
    nodes = {}
    for call in ast.walk(ast.parse(LAUNCH_FILE.read_text())):
        if not (isinstance(call, ast.Call) and getattr(call.func, "id", None) == "Node"):
            continue
        fields = {k.arg: k.value for k in call.keywords}
        params_file, names = None, set()
        for item in getattr(fields.get("parameters"), "elts", []):
            if isinstance(item, ast.Call) and item.func.id == "_params":  # _params(package, file)
                params_file = tuple(ast.literal_eval(arg) for arg in item.args)
            elif isinstance(item, ast.Dict):
                names |= {ast.literal_eval(key) for key in item.keys}
            elif isinstance(item, ast.Name) and item.id == "sim_time":
                names.add("use_sim_time")
        nodes[ast.literal_eval(fields["name"])] = {
            "package": ast.literal_eval(fields["package"]),
            "executable": ast.literal_eval(fields["executable"]),
            "params_file": params_file,
            "parameters": names,
        }
    return nodes


def _native_nodes(tmp_path: Path) -> dict[str, dict]:
    """The same fields from ``kneesim launch``'s command lines (recording)."""
    args = argparse.Namespace(subject="AB1", task="treadmill", mode="lockstep", updates=0, seed=0,
                              preset="seed")
    nodes = {}
    for node in graph_commands(args, tmp_path / "bag"):
        argv = node.argv
        params_file = names = None
        if "--params-file" in argv:
            path = Path(argv[argv.index("--params-file") + 1])
            params_file = (path.parent.parent.name, path.name)  # <package>/config/<file>
            names = {argv[i + 1].split(":=")[0] for i, arg in enumerate(argv) if arg == "-p"}
        nodes[node.name] = {"executable": Path(argv[0]).name, "params_file": params_file, "parameters": names}
    return nodes


def test_colcon_packages_install_the_console_scripts_of_pyproject() -> None:
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    declared = pyproject["project"]["scripts"]
    built = {}
    for package in pyproject["tool"]["setuptools"]["packages"]:
        for name, target in _console_scripts(ROOT / "src" / package / "setup.py").items():
            assert target.split(".")[0] == package, f"{package}/setup.py installs {name} from {target}"
            built[name] = target
    assert built == declared


def test_ros2_launch_starts_the_native_nodes_with_their_parameter_files(tmp_path) -> None:
    launched, native = _launch_nodes(), _native_nodes(tmp_path)
    assert set(launched) == set(native) == set(NODE_NAMES)
    for name, node in launched.items():
        assert node["executable"] == native[name]["executable"], name
        assert node["params_file"] == native[name]["params_file"], name
        if node["params_file"] is not None:
            package, file = node["params_file"]
            assert package == node["package"], name
            assert (ROOT / "src" / package / package / "config" / file).is_file(), name
        # The recorder takes command-line options, the others ROS parameters.
        if name != c.RECORDER_NODE:
            assert node["parameters"] == native[name]["parameters"], name


def test_docker_image_launches_the_bringup_graph() -> None:
    commands = [line for line in (ROOT / "Dockerfile").read_text().splitlines() if line.startswith("CMD ")]
    assert len(commands) == 1
    assert json.loads(commands[0][4:])[:4] == ["ros2", "launch", "kneesim_bringup", "graph.launch.py"]
    package_xml = (ROOT / "ros_ws/src/kneesim_bringup/package.xml").read_text()
    assert "<name>kneesim_bringup</name>" in package_xml
