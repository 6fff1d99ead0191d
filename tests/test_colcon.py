"""The colcon path, built and run: ``ros_ws/`` built with colcon into a temporary folder.

colcon-core, colcon-ros and ament_package come from the package index (the dev
extras), so the workspace the Docker image builds is built here too. From the
install space, with its setup.bash sourced, the graph of ``graph_definition``
runs for a few seconds of lockstep sim time: the installed executables, the
installed parameter files, the installed recorder writing the bag.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from knee_fsm_ic.settings import load_controller_config
from kneesim.ros_tools.bag import info, read_messages
from kneesim.ros_tools.bag_plot import main_plot, walk_log_from_bag
from kneesim.ros_tools.launch import NodeProcess, Supervisor, graph_definition
from kneesim_core.codecs import decode_status

from kneesim_core import contract as c

ROOT = Path(__file__).resolve().parents[1]
COLCON = Path(sys.executable).parent / "colcon"
PACKAGES = ["kneesim_core", "gait_sim", "knee_fsm_ic", "pice_tuner", "drl_agents", "kneesim", "kneesim_bringup"]
RUN_S = 6.0  # of lockstep sim time: 6,000 plant samples, five strides


@pytest.fixture(scope="module")
def workspace(tmp_path_factory) -> Path:
    """``colcon build`` of ros_ws/ (as the Dockerfile runs it) into a temporary folder."""
    if not COLCON.exists():
        pytest.fail(f"{COLCON} missing: colcon is in the dev extras (pip install -e '.[dev]')")
    base = tmp_path_factory.mktemp("colcon")
    result = subprocess.run(
        [str(COLCON), "--log-base", str(base / "log"), "build", "--base-paths", "../src", "src",
         "--build-base", str(base / "build"), "--install-base", str(base / "install"),
         "--parallel-workers", "2", "--event-handlers", "console_direct-"],
        cwd=ROOT / "ros_ws", capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return base / "install"


def sourced_env(install: Path) -> dict[str, str]:
    """This environment after ``source install/setup.bash``."""
    dump = subprocess.run(["bash", "-c", f"source {install}/setup.bash && env -0"], capture_output=True,
                          check=True, env=dict(os.environ)).stdout
    return dict(item.split("=", 1) for item in dump.decode().split("\0") if "=" in item)


def test_package_xml_dependencies_order_the_build() -> None:
    listed = subprocess.run([str(COLCON), "list", "--base-paths", "../src", "src", "--topological-order",
                             "--names-only"], cwd=ROOT / "ros_ws", capture_output=True, text=True, check=True)
    order = listed.stdout.split()
    assert sorted(order) == sorted(PACKAGES)
    graph = subprocess.run([str(COLCON), "graph", "--base-paths", "../src", "src", "--dot"],
                           cwd=ROOT / "ros_ws", capture_output=True, text=True, check=True).stdout
    # Each package comes after the kneesim packages it imports.
    for package, needs in {"gait_sim": ["kneesim_core"], "knee_fsm_ic": ["kneesim_core"],
                           "pice_tuner": ["kneesim_core", "gait_sim", "knee_fsm_ic"],
                           "drl_agents": ["kneesim_core", "gait_sim"],
                           "kneesim": ["kneesim_core", "gait_sim", "knee_fsm_ic", "pice_tuner", "drl_agents"],
                           "kneesim_bringup": ["kneesim", "gait_sim", "knee_fsm_ic", "pice_tuner"]}.items():
        for need in needs:
            assert order.index(need) < order.index(package), (need, package)
            assert f'"{package}" -> "{need}"' in graph, (package, need)
    # The controller needs no plant: fsm_ic gets the body weight as a parameter (issue 21).
    assert '"knee_fsm_ic" -> "gait_sim"' not in graph


def test_install_space_holds_what_the_launch_file_resolves(workspace: Path) -> None:
    """launch_ros finds lib/<package>/<executable>; the launch file reads share/<package>/config/<file>."""
    assert (workspace / "kneesim_bringup/share/kneesim_bringup/launch/graph.launch.py").is_file()
    for spec in graph_definition("AB1", "treadmill", "lockstep", 0, 0, "bag"):
        assert os.access(workspace / spec.package / "lib" / spec.package / spec.executable, os.X_OK), spec.name
        if spec.params_file is not None:
            assert (workspace / spec.package / "share" / spec.package / "config" / spec.params_file).is_file()
    pair = graph_definition("AB1", "treadmill", "lockstep", 0, 0, "bag", compose=True)[-1]
    assert os.access(workspace / pair.package / "lib" / pair.package / pair.executable, os.X_OK)
    # The nodes read the subject YAMLs as package data, next to their modules.
    assert [p.name for p in (workspace / "gait_sim/lib").rglob("gait_sim/config/subjects/*.yaml")]


@pytest.fixture(scope="module")
def installed_run(workspace: Path, tmp_path_factory) -> tuple[Path, Path, int]:
    """The installed graph, run for RUN_S of lockstep sim time: the install, the bag, the exit code."""
    env = sourced_env(workspace)
    env.update(ROS_DOMAIN_ID=str(1 + (os.getpid() * 3 + 71) % 100), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1")
    bag = tmp_path_factory.mktemp("installed_run") / "bag"
    nodes = []
    for spec in graph_definition("AB1", "treadmill", "lockstep", 0, 0, bag):
        config = workspace / spec.package / "share" / spec.package / "config"
        argv = [str(workspace / spec.package / "lib" / spec.package / spec.executable), *spec.arguments]
        argv += ["--ros-args", *spec.ros_arguments(config)]
        if spec.name == c.PLANT_NODE:
            argv += ["-p", f"duration_s:={RUN_S}"]
        nodes.append(NodeProcess(spec.name, argv))
    return workspace, bag, Supervisor(nodes, env).run(finisher=c.PLANT_NODE)


def test_installed_graph_runs_in_lockstep_and_records(installed_run) -> None:
    workspace, bag, code = installed_run
    env = sourced_env(workspace)
    where = subprocess.run([sys.executable, "-c", "import gait_sim, kneesim; print(gait_sim.__file__); "
                            "print(kneesim.__file__)"], env=env, capture_output=True, text=True, check=True)
    for line in where.stdout.split():
        assert Path(line).is_relative_to(workspace), f"imported {line}, not from the install space"
    help_text = subprocess.run([str(workspace / "kneesim/lib/kneesim/kneesim"), "--help"], env=env,
                               capture_output=True, text=True, timeout=60)
    assert help_text.returncode == 0 and "usage: kneesim" in help_text.stdout

    assert code == 0
    summary = info(bag)
    assert summary.complete, summary.problems
    # Every sample of the run recorded; fsm_ic answered each one in lockstep.
    assert summary.topics[c.JOINT_STATE.name].count == pytest.approx(RUN_S * 1000, abs=2)
    assert summary.topics[c.TORQUE_COMMAND.name].count >= RUN_S * 1000 - 2


def test_every_node_stamps_diagnostics_with_sim_time(installed_run) -> None:
    """One clock for /diagnostics: sim time (0 before /clock starts), no wall time (~1.8e9 s)."""
    _, bag, _ = installed_run
    stamps = {}
    for _, _, msg in read_messages(bag, [c.DIAGNOSTICS.name]):
        status = decode_status(msg)
        stamps.setdefault(status.name, []).append(1e-9 * status.stamp_ns)
    assert set(stamps) == {spec.name for spec in graph_definition("AB1", "treadmill", "lockstep", 0, 0, bag)}
    assert max(max(s) for s in stamps.values()) <= RUN_S + 0.01, stamps
    assert max(stamps[c.PLANT_NODE]) > 0


def test_bag_plot_draws_the_recorded_run(installed_run, tmp_path: Path, capsys) -> None:
    _, bag, _ = installed_run
    log, impedance = walk_log_from_bag(bag)
    assert len(log.t) == info(bag).topics[c.FSM_STATE.name].count and np.all(np.diff(log.t) > 0)
    # Strides cut at fsm_ic's heel strikes last as long as the true ones (within 5 % of a cycle).
    assert len(log.strides) >= 2 and len(log.heel_strikes) >= len(log.strides)
    true_cycles = np.diff(log.heel_strikes)
    for stride in log.strides:
        assert np.min(np.abs(true_cycles - stride.duration_s)) < 0.05 * stride.duration_s
    # The impedance in force at the start: fsm_ic's initial one, update index -1.
    initial = load_controller_config().impedance.to_set().as_array()
    assert impedance[0][0] == -1
    np.testing.assert_allclose(impedance[0][1], initial)
    plotted = subprocess.run([sys.executable, "-m", "kneesim.cli", "bag", "plot", str(bag), "--out",
                              str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert plotted.returncode == 0, plotted.stderr
    for name in ("knee_angle.png", "features.png", "impedance.png"):
        png = tmp_path / name
        assert str(png) in plotted.stdout and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert png.stat().st_size > 10_000  # drawn, not an empty canvas
    # Not a bag: refused by name, exit 2.
    assert main_plot(str(tmp_path), str(tmp_path / "none"), "treadmill") == 2
    assert "kneesim bag plot:" in capsys.readouterr().err
