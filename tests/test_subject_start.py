"""Issue 23, item 2: a per-subject starting impedance that does not look at the targets.

``kneesim.sim.subject_start``: the packaged start's K and C scaled by body mass / 75 kg,
walked, and the stance adjusted until the person walks safely (no fall, at most one
invalid stride, no safe mode); no safe start is an error with the measured reasons.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from gait_sim.subject import CONFIG_DIR
from knee_fsm_ic.settings import load_controller_config
from kneesim.sim.subject_start import NoSafeStartError, ranges_around, subject_start, walks_safely

FSM_DEFAULT = load_controller_config().impedance.to_set().as_array()
INITIAL_RANGES = load_controller_config().initial_ranges()


def test_ab1_starts_at_the_packaged_default_and_a_heavier_subject_scales_it(tmp_path):
    start, checks = subject_start("AB1", "treadmill", seed=1, detector="ds", strides=8)
    assert len(checks) == 1 and checks[0].accepted and checks[0].stance_scale == 1.0
    np.testing.assert_allclose(start, FSM_DEFAULT)  # AB1 is the 75 kg the default was found on
    data = yaml.safe_load((CONFIG_DIR / "subjects" / "AB1.yaml").read_text())
    data["name"], data["body"]["mass_kg"] = "HEAVY", 105.0
    path = tmp_path / "heavy.yaml"
    path.write_text(yaml.safe_dump(data))
    start, checks = subject_start(str(path), "treadmill", seed=1, detector="ds", strides=8)
    assert checks[-1].accepted
    expected = FSM_DEFAULT.copy()
    expected[:, [0, 2]] *= 105.0 / 75.0
    expected[np.ix_((0, 1), (0, 2))] *= checks[-1].stance_scale
    np.testing.assert_allclose(start, np.minimum(expected, [10.0, 120.0, 0.3]))
    np.testing.assert_array_equal(start[:, 1], FSM_DEFAULT[:, 1])  # angles do not scale


def test_no_safe_start_says_so_with_every_candidates_measured_reason():
    # A start that holds the knee at 60 deg in every phase: the person falls whatever the stance scale.
    bent = np.array([[9.0, 60.0, 0.3]] * 4)
    assert walks_safely("AB1", "treadmill", bent, detector="ds", strides=8).startswith("fell at")
    with pytest.raises(NoSafeStartError) as error:
        subject_start("AB1", "treadmill", detector="ds", strides=8, base=bent)
    message = str(error.value)
    print(f"\n{message}")
    assert message.startswith("no safe starting impedance for AB1 on treadmill (ds): body mass 75 kg")
    for scale in ("x1:", "x1.25:", "x1.5:", "x0.8:"):
        assert f"stance {scale} fell at" in message


def test_random_draws_around_a_start_keep_the_spread_of_the_seed_protocol():
    np.testing.assert_allclose(ranges_around(FSM_DEFAULT), INITIAL_RANGES)
    heavier = FSM_DEFAULT.copy()
    heavier[:, [0, 2]] *= 1.2
    heavier[2, 1] += 3.0
    ranges = ranges_around(heavier)
    np.testing.assert_allclose(ranges[:, 0, 0], INITIAL_RANGES[:, 0, 0] * 1.2)  # STF K x1.2
    np.testing.assert_allclose(ranges[:, 2, 1], INITIAL_RANGES[:, 2, 1] + 3.0)  # SWF theta_e +3 deg
    np.testing.assert_allclose(ranges[:, 1, 2], INITIAL_RANGES[:, 1, 2])  # STE C: 0 in the default
    assert np.all(ranges[0] <= heavier) and np.all(heavier <= ranges[1])
