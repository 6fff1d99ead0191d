"""Issue 21, point 5: each configuration value lives in one place; derived values are computed at load.

Each test changes the one place a value lives (a copy of the packaged YAML) and checks that what is
derived from it follows, so a hand copy elsewhere (a dataclass default, a literal table, a node
parameter default) would make it fail.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml
from knee_fsm_ic.impedance import ImpedanceBounds
from knee_fsm_ic.settings import DEFAULT_CONFIG_PATH, load_controller_config
from kneesim_core.config import ConfigError
from pice_tuner.config import PRESETS, load_tuner_config

from knee_fsm_ic import fsm_node

PACKAGED = yaml.safe_load(DEFAULT_CONFIG_PATH.read_text())
# What INITIAL_RANGES was, by hand, before it was derived: the derivation must give it bit for bit,
# or every seeded random initial impedance (and the published trials) would change.
FORMER_INITIAL_RANGES = np.array([
    [[2.16, 0.0, 0.12], [0.19, 13.0, 0.0], [0.47, 35.0, 0.02], [0.82, 0.0, 0.094]],
    [[5.04, 6.0, 0.28], [0.45, 31.0, 0.005], [1.11, 51.0, 0.046], [1.9, 4.0, 0.22]],
])


def _config_with(tmp_path: Path, **changes):
    data = yaml.safe_load(DEFAULT_CONFIG_PATH.read_text())
    for dotted, value in changes.items():
        *parents, key = dotted.split("__")
        node = data
        for parent in parents:
            node = node[parent]
        node[key] = value
    path = tmp_path / "controller.yaml"
    path.write_text(yaml.safe_dump(data))
    return load_controller_config(path)


def test_initial_ranges_are_the_former_table_bit_for_bit() -> None:
    ranges = load_controller_config().initial_ranges()
    assert ranges.shape == FORMER_INITIAL_RANGES.shape
    assert np.array_equal(ranges, FORMER_INITIAL_RANGES), ranges - FORMER_INITIAL_RANGES


def test_initial_ranges_follow_the_default_impedance_and_the_spread(tmp_path) -> None:
    base = load_controller_config().initial_ranges()
    stiffer = _config_with(tmp_path, impedance__stf={"stiffness_nm_per_deg": 5.0, "equilibrium_deg": 0.0,
                                                      "damping_nms_per_deg": 0.2})
    np.testing.assert_array_equal(stiffer.initial_ranges()[:, 0, 0], [3.0, 7.0])  # 5 x (1 -+ 0.4)
    np.testing.assert_array_equal(stiffer.initial_ranges()[:, 1:], base[:, 1:])
    narrower = _config_with(tmp_path, initial_impedance_spread__relative_spread=0.1)
    np.testing.assert_array_equal(narrower.initial_ranges()[:, 0, 0], [3.24, 3.96])  # 3.6 x (1 -+ 0.1)
    wider_swing = _config_with(tmp_path, initial_impedance_spread__equilibrium_half_range_deg={
        "stf": 6.0, "ste": 9.0, "swf": 12.0, "swe": 4.0})
    np.testing.assert_array_equal(wider_swing.initial_ranges()[:, 2, 1], [31.0, 55.0])
    # Both ends stay inside the bounds, which also come from the file.
    tight = _config_with(tmp_path, impedance_bounds__stiffness_nm_per_deg=[0.0, 4.0])
    assert tight.initial_ranges()[1, 0, 0] == 4.0


def test_a_spread_missing_a_phase_is_refused_by_name(tmp_path) -> None:
    with pytest.raises(ConfigError, match="equilibrium_half_range_deg: one value per phase"):
        _config_with(tmp_path, initial_impedance_spread__equilibrium_half_range_deg={"stf": 6.0})


def test_impedance_bounds_have_no_defaults_of_their_own(tmp_path) -> None:
    """The bounds are the YAML's: the dataclass has none to drift from it."""
    assert all(f.default is dataclasses.MISSING for f in dataclasses.fields(ImpedanceBounds))
    wider = _config_with(tmp_path, impedance_bounds__damping_nms_per_deg=[0.0, 0.5])
    assert wider.impedance_bounds.to_bounds().damping == (0.0, 0.5)


def test_the_rate_limit_lives_in_the_controller_config(tmp_path) -> None:
    """fsm_ic's max_impedance_step defaults to the controller configuration's, not to a literal."""
    assert "max_impedance_step" not in {p.name for p in fsm_node.PARAMS}
    node_yaml = yaml.safe_load((DEFAULT_CONFIG_PATH.parent / "fsm_node.yaml").read_text())
    assert "max_impedance_step" not in node_yaml["fsm_ic"]["ros__parameters"]
    changed = _config_with(tmp_path, max_impedance_step={"stiffness_nm_per_deg": 0.25, "equilibrium_deg": 2.0,
                                                         "damping_nms_per_deg": 0.001})
    np.testing.assert_array_equal(changed.max_impedance_step.as_array(), [0.25, 2.0, 0.001])


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_the_rate_limit_admits_every_step_the_tuner_can_take(preset) -> None:
    """The relation the stale "10 times the tuner's step" comment stood for, measured: the largest
    change one update can make (action_step times the largest |u|) is within fsm_ic's limit, or
    fsm_ic would refuse the tuner's own updates."""
    tuner = load_tuner_config(preset=preset)
    pice = tuner.pice_config()
    largest_u = max(abs(pice.action_low), abs(pice.action_high))
    largest_change = (tuner.action_step * largest_u).max(axis=0)
    limit = load_controller_config().max_impedance_step.as_array()
    assert np.all(largest_change <= limit), (preset, largest_change, limit)


@pytest.mark.parametrize("subject", ["AB1", "TF1"])
def test_the_launchers_give_fsm_ic_the_subjects_body_weight(subject) -> None:
    """fsm_ic has no default mass: graph_definition (both launchers) passes the subject's body weight,
    the value the in-process loop gives the controller (Plant.body_weight)."""
    from gait_sim.plant import Plant
    from gait_sim.subject import body_weight_n, load_subject, load_task
    from kneesim.ros_tools.launch import graph_definition

    spec = next(s for s in graph_definition(subject, "treadmill", "lockstep", 0, 0, None) if s.name == "fsm_ic")
    overrides = dict(spec.overrides)
    assert "subject" not in overrides
    passed = float(overrides["body_weight_n"])
    assert passed == body_weight_n(load_subject(subject))
    assert passed == Plant(load_subject(subject), load_task("treadmill"), seed=0).body_weight
    node_yaml = yaml.safe_load((DEFAULT_CONFIG_PATH.parent / "fsm_node.yaml").read_text())
    assert "body_weight_n" not in node_yaml["fsm_ic"]["ros__parameters"]
    assert next(p for p in fsm_node.PARAMS if p.name == "body_weight_n").default is float  # required


def test_bounds_as_published_read_back_and_a_bad_array_is_refused() -> None:
    """/knee/impedance_bounds carries ImpedanceBounds.as_array(); the update node reads it with from_array."""
    bounds = load_controller_config().impedance_bounds.to_bounds()
    assert bounds.as_array().shape == (2, 3)
    assert ImpedanceBounds.from_array(bounds.as_array()) == bounds
    for bad in (np.zeros((2, 2)), [[0.0, 0.0, 0.0], [10.0, np.nan, 0.3]],
                [[0.0, 130.0, 0.0], [10.0, 120.0, 0.3]], [[-1.0, 0.0, 0.0], [10.0, 120.0, 0.3]]):
        with pytest.raises(ValueError, match="bounds must be"):
            ImpedanceBounds.from_array(np.asarray(bad))
