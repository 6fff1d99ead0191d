"""Fixtures shared by several test modules."""

from __future__ import annotations

from pathlib import Path

import pytest
from kneesim.experiments.provenance import README_BEGIN, README_END

from kneesim import cli

# Modules whose tests run ROS nodes over DDS (node processes, or rclpy contexts of their own).
# Their deadlines are wall-clock, so `make test` runs them after the rest, alone
# (`-m ros_graph`), while the in-process tests share the cores through pytest-xdist.
ROS_GRAPH_MODULES = frozenset({
    "test_bag_tools", "test_colcon", "test_contract_codecs", "test_graph", "test_graph_attacks",
    "test_graph_bad_input", "test_graph_bounds", "test_graph_faults", "test_node_support",
    "test_plant_node_person", "test_rclpy_private_api", "test_recorder",
})


@pytest.hookimpl(tryfirst=True)  # before xdist's own hook reads the groups
def pytest_collection_modifyitems(config, items) -> None:
    """Mark the ROS-graph modules, and keep each module on one xdist worker (its module
    fixtures are built once), with every test of ``quick_all`` on the same one."""
    for item in items:
        module = item.path.stem
        if module in ROS_GRAPH_MODULES:
            item.add_marker(pytest.mark.ros_graph)
        group = "quick_all" if "quick_all" in item.fixturenames else module
        item.add_marker(pytest.mark.xdist_group(group))


@pytest.fixture(scope="session")
def quick_all(tmp_path_factory) -> tuple[Path, Path]:
    """``kneesim experiment all --quick`` (seed 0, one trial, default initial impedance, both tuner
    presets) into a temporary docs/ folder, with a README whose results block it rewrites.

    Returns (docs folder, README path); the reports are under ``docs/results/<preset>/<experiment>``.
    """
    docs = tmp_path_factory.mktemp("docs")
    readme = docs / "README.md"
    readme.write_text(f"# x\n\nbefore\n\n{README_BEGIN}\nold figures\n{README_END}\n\nafter\n")
    assert cli.main(["experiment", "all", "--quick", "--trials", "1", "--initial", "default",
                     "--out", str(docs / "results"), "--readme", str(readme)]) == 0
    return docs, readme
