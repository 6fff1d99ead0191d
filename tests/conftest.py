"""Fixtures shared by several test modules."""

from __future__ import annotations

from pathlib import Path

import pytest
from filelock import FileLock
from kneesim.experiments.provenance import README_BEGIN, README_END

from kneesim import cli

# Modules whose tests run ROS nodes over DDS (node processes, or rclpy contexts of their own).
# Their deadlines are wall-clock, so `make test` runs them after the rest, alone
# (`-m ros_graph`), while the in-process tests share the cores through pytest-xdist.
ROS_GRAPH_MODULES = frozenset({
    "test_bag_tools", "test_colcon", "test_contract_codecs", "test_graph", "test_graph_attacks",
    "test_graph_bad_input", "test_graph_bounds", "test_graph_faults", "test_graph_update_stream",
    "test_node_support", "test_plant_node_person", "test_rclpy_private_api", "test_recorder",
})


def pytest_collection_modifyitems(config, items) -> None:
    for item in items:
        if item.path.stem in ROS_GRAPH_MODULES:
            item.add_marker(pytest.mark.ros_graph)


@pytest.fixture(scope="session")
def quick_all(tmp_path_factory, worker_id) -> tuple[Path, Path]:
    """``kneesim experiment all --quick`` (seed 0, one trial, default initial impedance, both tuner
    presets) into a temporary docs/ folder, with a README whose results block it rewrites.

    Made once per test run: under pytest-xdist every worker has a session of its own, so the
    first worker to need it runs it and the others wait for it and read it (tests only read it).

    Returns (docs folder, README path); the reports are under ``docs/results/<preset>/<experiment>``.
    """
    shared = tmp_path_factory.getbasetemp()
    shared = shared.parent if worker_id != "master" else shared
    docs, done = shared / "quick_all_docs", shared / "quick_all_docs.done"
    readme = docs / "README.md"
    with FileLock(f"{docs}.lock"):
        if not done.exists():
            docs.mkdir()
            readme.write_text(f"# x\n\nbefore\n\n{README_BEGIN}\nold figures\n{README_END}\n\nafter\n")
            assert cli.main(["experiment", "all", "--quick", "--trials", "1", "--initial", "default",
                             "--out", str(docs / "results"), "--readme", str(readme)]) == 0
            done.touch()
    return docs, readme
