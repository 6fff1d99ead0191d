"""The reactive person reacts to the knee's impedance the physically expected way, and a fall ends
a walk cleanly with its reason (issue 19).

AB1's treadmill walk, the FSM (Dempster-Shafer) at knee_fsm_ic.factory.PUBLISHED_IMPEDANCE, the
reactive person with gait_sim.person.BOTH_TASKS_GAINS (benchmarks/pice_plant_sensitivity.py's
default gains), plant seed 0, 16 s walks, the FSM's stride features from stride 3. One lab
action step moves most features by less than the noise of a 4-stride mean
(benchmarks/pice_plant_sensitivity.py prints the table), so the steps here are many lab steps:
STF K +1 Nm/deg (20 steps), SWF theta_e +10 deg (10), SWE C +0.007 Nms/deg (14).

The person alternates two kinds of stride (swing peaks near 50 and 64 deg, SWE durations near 23
and 27 %), so a stride's features scatter far more than a 4-stride mean's. The walks share
the plant seed, so stride i of the changed walk is compared with stride i of the default's: the
mean of those differences must exceed twice its standard error (their SD / sqrt(n)), so that a
sign that noise could give does not pass. Measured 2026-12-21 (11 strides): STF peak -3.5 deg
(SE 1.0), swing peak +2.4 deg (SE 0.44), SWE duration +1.3 % of the stride (SE 0.33). SWE C
+0.004 moved it by +0.06 % (SE 0.27) only: the SWE duration does not follow C smoothly.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from gait_sim.person import BOTH_TASKS_GAINS
from knee_fsm_ic.factory import PUBLISHED_IMPEDANCE
from knee_fsm_ic.impedance import ImpedanceSet
from kneesim.sim.tuning import check_feasible
from kneesim.sim.walk import WalkLog, walk

SECONDS = 16.0
SKIP = 2  # gait initiation


def _walk(change: tuple[int, int, float] | None = None, seconds: float = SECONDS) -> WalkLog:
    impedance = PUBLISHED_IMPEDANCE.copy()
    if change is not None:
        phase, column, delta = change
        impedance[phase, column] += delta
    _, log = walk("AB1", "treadmill", seconds, seed=0, person="reactive",
                  impedance=ImpedanceSet.from_array(impedance), reactive_gains=BOTH_TASKS_GAINS)
    return log


def _features(log: WalkLog) -> tuple[np.ndarray, np.ndarray]:
    """P [deg] and D [% of the stride] of the valid strides after the first two, each (n, 4)."""
    valid = [s for s in log.strides[SKIP:] if s.valid]
    assert log.fell_at is None, f"fell at {log.fell_at} s: {log.fall_reason}"
    assert len(valid) >= 5, len(valid)
    return (np.array([s.peak_angle_deg for s in valid]),
            100.0 * np.array([s.duration_fraction for s in valid]))


@pytest.fixture(scope="module")
def default_features() -> dict[str, np.ndarray]:
    P, D = _features(_walk())
    return {"P": P, "D": D}


@pytest.mark.parametrize(("change", "kind", "feature_phase", "sign"), [
    ((0, 0, 1.0), "P", 0, -1),     # raising STF K lowers the stance flexion peak
    ((2, 1, 10.0), "P", 2, +1),    # raising SWF theta_e raises the swing peak
    ((3, 2, 0.007), "D", 3, +1),   # raising SWE C delays terminal extension (a longer SWE)
], ids=["STF K up: lower stance peak", "SWF theta_e up: higher swing peak", "SWE C up: longer SWE"])
def test_the_feature_moves_the_expected_way_beyond_the_noise(
        default_features, change, kind, feature_phase, sign) -> None:
    before = default_features[kind][:, feature_phase]
    P, D = _features(_walk(change))
    after = {"P": P, "D": D}[kind][:, feature_phase]
    n = min(before.size, after.size)
    differences = after[:n] - before[:n]  # stride by stride: the walks share their noise
    standard_error = differences.std(ddof=1) / math.sqrt(n)
    assert sign * differences.mean() > 2.0 * standard_error, (differences.mean(), standard_error)

def test_a_fall_ends_the_walk_with_its_reason() -> None:
    """SWE K 0.4 Nm/deg (the published default 0.2) drops AB1's pelvis within 3 s (measured 2.6 s):
    the walk stops at the fall with the plant's reason, no exception; the tuner's feasibility
    check, walking the same impedance on the reactive person, refuses it with that reason."""
    stiff_extension = (3, 0, 0.2)
    log = _walk(stiff_extension, seconds=6.0)
    assert log.fell_at is not None and log.fell_at < 5.0, log.fell_at
    assert log.t[-1] == pytest.approx(log.fell_at)  # the loop stopped at the fall
    assert log.fall_reason is not None
    assert log.fall_reason.startswith(("pelvis at", "trunk leaning")), log.fall_reason
    if log.fall_reason.startswith("pelvis at"):  # the measured height below the threshold it names
        height, threshold = (float(word) for word in log.fall_reason.split() if word[0].isdigit())
        assert height <= threshold
    impedance = PUBLISHED_IMPEDANCE.copy()
    impedance[3, 0] += 0.2
    check = check_feasible("AB1", "treadmill", impedance, seed=0, detector="ds", person="reactive",
                           reactive_gains=BOTH_TASKS_GAINS, margin=math.inf)
    assert not check.accepted
    assert check.reason == f"fell at {log.fell_at:.2f} s ({log.fall_reason})"
