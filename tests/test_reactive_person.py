"""The reactive person (issue 19): contact by physics only, a free trunk, walking by its own control.

Measured on AB1's treadmill walk with the FSM at knee_fsm_ic.factory.PUBLISHED_IMPEDANCE. The
reactive person does not meet issue 19's acceptance yet (benchmarks/plant_physiology.py):
what is asserted here is what it does today, and the invariants the issue asks for.
With the default gains the walk is fragile: seed 0 (the sensor noise the FSM reads) walks
13.1 s, seeds 1-4 3.1, 1.3, 8.6 and 9.0 s, so a change anywhere in the closed loop may shorten
seed 0's walk too; re-measure then, and do not lower the bar without saying so.
gait_sim.person.AB1_TREADMILL_GAINS (a CMA-ES search, benchmarks/fit_reactive_person.py) walks
AB1's treadmill 30 s on seeds 0-4 (re-measured 2026-12-20: every seed 30 s, strides
1.52 s, prosthetic stance 0.315 of the stride); the test below asserts 20 s on two seeds.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import sys
from pathlib import Path

import numpy as np
import pytest
from gait_sim.person import (
    AB1_TREADMILL_GAINS,
    AB1_TREADMILL_SWING_GAINS,
    ACCEPTANCE_WEIGHTED_GAINS,
    BOTH_TASKS_GAINS,
    PRE_SWING_LIMIT_GAINS,
    ROBUST_TREADMILL_GAINS,
    SHARED_TRUNK_GAINS,
    SOFT_LANDING_GAINS,
    TERMINAL_EXTENSION_GAINS,
    TREADMILL_GAINS,
    LegState,
    ReactivePerson,
)
from gait_sim.plant import Plant
from gait_sim.subject import load_subject, load_task
from knee_fsm_ic.controller import FsmImpedanceController
from knee_fsm_ic.factory import PUBLISHED_IMPEDANCE
from knee_fsm_ic.features import average_features
from knee_fsm_ic.impedance import ImpedanceSet
from knee_fsm_ic.settings import load_controller_config
from kneesim.sim.walk import walk

SLIDE_Z = 1  # the pelvis link hangs from this joint; its reaction holds the pelvis's pitch


class Invariants:
    """Records, every step, what issue 19 says must not happen to the ground and the trunk."""

    def __init__(self) -> None:
        self.ground_poses: set[tuple[float, ...]] = set()
        self.ground_bodies: set[int] = set()
        self.bodies: set[int] = set()
        self.constraints: set[int] = set()
        self.pitch_torque: list[float] = []
        self.x: list[float] = []

    def __call__(self, plant: Plant) -> None:
        p = plant._p
        if plant.steps == 1:
            p.enableJointForceTorqueSensor(plant._body, SLIDE_Z, True)
        for ground in plant.grounds:
            position, orientation = p.getBasePositionAndOrientation(ground)
            self.ground_poses.add(tuple(position) + tuple(orientation))
        for contact in p.getContactPoints(plant._body):
            self.ground_bodies.add(contact[2])
        self.bodies.add(p.getNumBodies())
        self.constraints.add(p.getNumConstraints())
        if plant.steps > 1:
            self.pitch_torque.append(p.getJointState(plant._body, SLIDE_Z)[2][4])
        self.x.append(p.getJointState(plant._body, 0)[0])


@pytest.fixture(scope="module")
def reactive_walk():
    invariants = Invariants()
    plant, log = walk("AB1", "treadmill", 8.0, seed=0, person="reactive", on_step=invariants)
    return plant, log, invariants


def test_walks_eight_seconds_by_physics(reactive_walk) -> None:
    plant, log, invariants = reactive_walk
    assert log.fell_at is None, f"fell at {log.fell_at} s"
    distance = invariants.x[-1] - invariants.x[0]
    # It keeps up with the belt (0.6 m/s) to within a fifth, held by the handrail only.
    assert distance == pytest.approx(0.6 * 8.0, rel=0.2), distance
    # Both feet take steps: the sound foot lands (its vertical force rises through 50 N)
    # at least once a second.
    sound = np.asarray(log.grf_sound) > 50.0
    landings = np.count_nonzero(sound[1:] & ~sound[:-1])
    assert landings >= 8, landings
    assert len(log.heel_strikes) >= 8


def test_one_ground_never_moved_and_no_constraint_on_the_trunk(reactive_walk) -> None:
    plant, _, invariants = reactive_walk
    assert len(plant.grounds) == 1
    assert invariants.ground_poses == {(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)}
    # Both feet touched that one ground and nothing else, and nothing was added to the world.
    assert invariants.ground_bodies == set(plant.grounds)
    assert invariants.bodies == {2} and invariants.constraints == {0}
    # The pelvis link's pitch is held by its joint, but nothing acts on it there: the hips'
    # torques reach the trunk through its own free joint (gait_sim.model).
    assert np.abs(invariants.pitch_torque).max() < 1e-6


def test_the_scripted_person_holds_its_trunk() -> None:
    """The same measurement on the scripted person reads the torque that holds its trunk up,
    so the check above can fail."""
    invariants = Invariants()
    plant, log = walk("AB1", "treadmill", 2.0, seed=0, on_step=invariants)
    assert len(plant.grounds) == 2 and len(invariants.ground_poses) > 1  # its grounds drop in swing
    assert np.median(np.abs(invariants.pitch_torque)) > 5.0


def test_bad_person_is_refused() -> None:
    with pytest.raises(ValueError, match="person must be one of scripted, reactive, reflex"):
        Plant(load_subject("AB1"), load_task("treadmill"), person="puppet")


@pytest.mark.parametrize("seed", [1, 4])
def test_the_searched_gains_walk_twenty_seconds_on_other_seeds(seed: int) -> None:
    """The defaults fall after 3.1 s (seed 1) and 9.0 s (seed 4); the searched gains walk on."""
    plant = Plant(load_subject("AB1"), load_task("treadmill"), seed=seed, person="reactive",
                  reactive_gains=AB1_TREADMILL_GAINS)
    controller = FsmImpedanceController(load_controller_config(), body_weight_n=plant.body_weight)
    assert controller.set_impedance(ImpedanceSet.from_array(PUBLISHED_IMPEDANCE))[0]
    strikes, previous, torque = [], LegState.STANCE, 0.0
    for _ in range(20000):
        torque = controller.step(plant.step(torque))
        assert not plant.truth.fallen, f"fell at {plant.t:.2f} s"
        state = plant._person.state[1]
        if state is LegState.STANCE and previous is not LegState.STANCE:
            strikes.append(plant.t)
        previous = state
    plant.close()
    # Regular strides (measured 1.52 s, CV 3 %), near the normative 1.3-1.4 s at 0.6 m/s.
    strides = np.diff(strikes[2:])
    assert 9 <= strides.size <= 12, strides  # 20 s of 1.5 s strides, less gait initiation
    assert 1.35 < strides.mean() < 1.7 and strides.std() / strides.mean() < 0.1, strides


def _fit_module():
    """benchmarks/fit_reactive_person.py (which imports benchmarks/plant_physiology.py)."""
    sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))
    try:
        return importlib.import_module("fit_reactive_person")
    finally:
        sys.path.pop(0)


@functools.cache
def _walk_case(subject: str, task: str, seed: int, seconds: float, gains) -> dict[str, float]:
    """fit_reactive_person.walk_case, once per module for each case (two tests share a walk)."""
    return _fit_module().walk_case(subject, task, seed, seconds, gains)


def test_search_cost_pulls_towards_a_physiological_gait() -> None:
    """benchmarks/fit_reactive_person.py's cost: the stance term keeps pulling far below
    0.58 (its former cap stopped at 0.48), sound-leg GRF humps and the handrail's force
    cost, and a fall costs more than any gait."""
    fit = _fit_module()
    person = {"walked_s": 20.0, "strides": 12, "stride_s": 1.35, "stance": 0.62, "hump1_bw": 1.1,
              "hump2_bw": 1.1, "tether_n": 0.0, "body_weight_n": 700.0, "toe_off_knee_deg": 35.0,
              "swing_peak_deg": 58.0, "swing_peak_pct": 71.0, "stance_max_deg": 15.0,
              "stance_max_pct": 14.0, "r": 0.95, "rms_deg": 6.0, "cv_pct": 2.0}
    assert sum(fit.gait_terms(person).values()) == 0.0
    hops = [fit.cost([{**person, "stance": stance}], 20.0) for stance in (0.45, 0.35, 0.25)]
    assert hops[0] < hops[1] < hops[2], hops
    assert fit.cost([{**person, "hump1_bw": 4.0}], 20.0) > fit.cost([{**person, "hump1_bw": 2.0}], 20.0)
    assert fit.cost([{**person, "tether_n": 70.0}], 20.0) > fit.cost([person], 20.0)
    assert fit.cost([{**person, "cv_pct": 50.0}], 20.0) > fit.cost([person], 20.0)
    far = {**person, "stance": 0.3, "hump1_bw": 4.0, "tether_n": 80.0, "toe_off_knee_deg": 20.0,
           "swing_peak_deg": 18.0, "swing_peak_pct": 52.0, "stance_max_deg": 38.0, "r": -0.3, "rms_deg": 22.0}
    fell = {**person, "walked_s": 10.0}
    assert fit.cost([far, person], 20.0) < fit.cost([fell, person], 20.0)
    # --gait-weight and --term-weight: the defaults are the cost above; a term's weight scales
    # only that term, and weight 0 drops it.
    handrail = {**person, "tether_n": 70.0, "stance": 0.5}
    assert fit.cost([handrail], 20.0, 0.2, {}) == fit.cost([handrail], 20.0)
    assert fit.cost([handrail], 20.0, 1.0) == pytest.approx(5.0 * fit.cost([handrail], 20.0))
    without = fit.cost([handrail], 20.0, 1.0, {"tether": 0.0})
    assert without == pytest.approx(fit.cost([{**handrail, "tether_n": 0.0}], 20.0, 1.0))
    assert fit.cost([handrail], 20.0, 1.0, {"tether": 0.0, "stance": 2.0}) == pytest.approx(2.0 * without)


def test_the_swing_strategy_gains_load_the_prosthesis() -> None:
    """AB1_TREADMILL_SWING_GAINS (the residual hip's swing strategy) against AB1_TREADMILL_GAINS
    on seed 1, 20 s: the prosthesis carries a longer stance and the sound leg lands softer.
    Measured 2026-12-20 (120 s, seed 0): stance 0.565 against 0.31, sound GRF first hump
    1.64 against 3.96 BW, swing peak 45 against 18 deg, r 0.83 against -0.34 (Schwartz)."""
    fit = _fit_module()
    old = fit.walk_case("AB1", "treadmill", 1, 20.0, AB1_TREADMILL_GAINS)
    new = fit.walk_case("AB1", "treadmill", 1, 20.0, AB1_TREADMILL_SWING_GAINS)
    assert new["walked_s"] == pytest.approx(20.0, abs=0.01) and new["strides"] >= 12, new
    assert 0.52 < new["stance"] < 0.62 and old["stance"] < 0.4, (new["stance"], old["stance"])
    assert new["hump1_bw"] < 2.0 < old["hump1_bw"], (new["hump1_bw"], old["hump1_bw"])
    assert 38.0 < new["swing_peak_deg"] < 55.0 and 68 <= new["swing_peak_pct"] <= 78, new
    assert new["r"] > 0.75 > old["r"], (new["r"], old["r"])


def test_the_treadmill_gains_walk_a_transfemoral_subject() -> None:
    """TREADMILL_GAINS on TF2's treadmill walk (seed 1, 20 s; it walks 120 s on seeds 0-2):
    sound GRF humps near body weight and a knee curve close to Schwartz's. Measured
    2026-12-20 (120 s, seed 0): stance 0.54, humps 1.20 / 1.38 BW, r 0.93, RMS 6.8 deg,
    swing peak 57 deg at 70 %."""
    walk = _fit_module().walk_case("TF2", "treadmill", 1, 20.0, TREADMILL_GAINS)
    assert walk["walked_s"] == pytest.approx(20.0, abs=0.01) and walk["strides"] >= 12, walk
    assert 0.5 < walk["stance"] < 0.6, walk["stance"]
    assert 0.9 < walk["hump1_bw"] < 1.6 and 0.9 < walk["hump2_bw"] < 1.6, walk
    assert walk["r"] > 0.85 and walk["rms_deg"] < 10.0, walk
    assert 45.0 < walk["swing_peak_deg"] < 65.0 and 66 <= walk["swing_peak_pct"] <= 76, walk


def test_the_both_tasks_gains_walk_level_ground_without_a_handrail() -> None:
    """BOTH_TASKS_GAINS on AB2's level-ground walk (seed 0, 20 s; it walks 120 s), where
    TREADMILL_GAINS falls at 12.7 s: no handrail force, a stance in the normative range and a
    knee curve close to Schwartz's. Measured 2026-12-20 (120 s): stance 0.579, r 0.91, RMS
    8.7 deg, swing peak 65 deg at 76 %, CV 1.1 %; its first sound GRF hump is 3.4 BW."""
    walk = _fit_module().walk_case("AB2", "level_ground", 0, 20.0, BOTH_TASKS_GAINS)
    assert walk["walked_s"] == pytest.approx(20.0, abs=0.01) and walk["strides"] >= 15, walk
    assert walk["tether_n"] == 0.0
    assert 0.56 < walk["stance"] < 0.62, walk["stance"]
    assert walk["r"] > 0.85 and walk["rms_deg"] < 11.0, walk
    assert 55.0 < walk["swing_peak_deg"] < 72.0 and walk["cv_pct"] < 3.0, walk


def test_the_robust_treadmill_gains_walk_where_the_both_tasks_gains_fall() -> None:
    """ROBUST_TREADMILL_GAINS on AB2's treadmill walk (seed 0, 20 s), where BOTH_TASKS_GAINS
    falls at 5.8 s: it walks, with swing peak, stance maximum, knee curve and stride CV inside
    issue 19's acceptance ranges. Measured 2026-12-21, 20 s: swing peak 51.2 deg at 70 %,
    stance maximum 19.8 deg at 10 %, r 0.918 / RMS 8.3 deg against Schwartz, CV 4.75 %; still
    short of it: stance 0.545, toe-off knee 11.9 deg, sound GRF humps 1.89 / 1.91 BW (120 s:
    benchmarks/plant_physiology.py --persons reactive --reactive-gains robust_treadmill)."""
    old = _walk_case("AB2", "treadmill", 0, 20.0, BOTH_TASKS_GAINS)
    new = _walk_case("AB2", "treadmill", 0, 20.0, ROBUST_TREADMILL_GAINS)
    assert old["walked_s"] < 10.0, old["walked_s"]
    assert new["walked_s"] == pytest.approx(20.0, abs=0.01) and new["strides"] >= 14, new
    assert 45.0 <= new["swing_peak_deg"] <= 65.0 and 66 <= new["swing_peak_pct"] <= 76, new
    # The stance maximum sits at the goal's edge (19.8 deg against <= 20): half a degree of slack.
    assert 5.0 <= new["stance_max_deg"] <= 20.5 and new["stance_max_pct"] < 25, new
    assert new["r"] > 0.9 and new["rms_deg"] < 10.0, new
    assert 1.0 <= new["cv_pct"] <= 5.5, new["cv_pct"]
    assert new["stance"] > 0.52 and new["hump1_bw"] < 2.1, new  # not yet 0.58 and 1.4 BW


# The sound leg's landing (gait_sim.person's loading response and late-swing knee damping) at
# the values of a CMA-ES search around ROBUST_TREADMILL_GAINS (benchmarks/fit_reactive_person.py,
# 2026-12-21, 20 s per case; rounded to 4 digits), added to ROBUST_TREADMILL_GAINS unchanged.
LANDING_VALUES = {"loading_response_s": 0.0758, "loading_knee": 0.2924, "loading_knee_stiffness": 3.629,
                  "loading_knee_damping_time": 0.1424, "loading_ankle_stiffness": 6.818,
                  "late_swing_knee_damping_scale": 2.1746}


def test_the_loading_response_lands_the_sound_leg_softer_and_loads_the_prosthesis_longer() -> None:
    """ROBUST_TREADMILL_GAINS with and without :data:`LANDING_VALUES` on AB2's treadmill walk
    (seed 0, 20 s; the walk of the test above): the sound leg's first GRF hump 1.23 against
    1.89 BW, the prosthetic stance 0.569 against 0.545, the toe-off knee 23.9 against 11.9 deg,
    the stride CV 1.4 against 4.8 % (measured 2026-12-21). The same gains on AB1's treadmill
    walk, seed 1, fall at 2.5 s (ROBUST_TREADMILL_GAINS walks 120 s): not a kept gain set."""
    old = _walk_case("AB2", "treadmill", 0, 20.0, ROBUST_TREADMILL_GAINS)
    new = _walk_case("AB2", "treadmill", 0, 20.0, dataclasses.replace(ROBUST_TREADMILL_GAINS, **LANDING_VALUES))
    assert new["walked_s"] == pytest.approx(20.0, abs=0.01) and new["strides"] >= 14, new
    assert new["hump1_bw"] < 1.5 < old["hump1_bw"], (new["hump1_bw"], old["hump1_bw"])
    assert new["stance"] > old["stance"] + 0.01, (new["stance"], old["stance"])
    assert new["toe_off_knee_deg"] > old["toe_off_knee_deg"] + 8.0, (new, old)
    assert new["cv_pct"] < 3.0 < old["cv_pct"], (new["cv_pct"], old["cv_pct"])


def test_the_soft_landing_gains_walk_level_ground_where_the_robust_treadmill_gains_fall() -> None:
    """SOFT_LANDING_GAINS on AB1's level-ground walk (seed 0, 20 s, no handrail), where
    ROBUST_TREADMILL_GAINS falls at 8.7 s with a stride CV of 14.5 %: measured 2026-12-21,
    prosthetic stance 0.61, toe-off knee 30.2 deg, stride CV 1.4 %, r 0.94 / RMS 7.7 deg
    against Schwartz, first sound GRF hump 1.80 BW (ROBUST_TREADMILL_GAINS 2.29)."""
    old = _walk_case("AB1", "level_ground", 0, 20.0, ROBUST_TREADMILL_GAINS)
    new = _walk_case("AB1", "level_ground", 0, 20.0, SOFT_LANDING_GAINS)
    assert old["walked_s"] < 12.0, old
    assert new["walked_s"] == pytest.approx(20.0, abs=0.01) and new["strides"] >= 14, new
    assert 0.58 <= new["stance"] <= 0.70 and new["toe_off_knee_deg"] >= 25.0, new  # issue 19's ranges
    assert new["cv_pct"] < 5.0 < old["cv_pct"], (new["cv_pct"], old["cv_pct"])
    assert new["r"] >= 0.9 and new["rms_deg"] <= 12.0, new
    assert new["hump1_bw"] < old["hump1_bw"] - 0.3, (new["hump1_bw"], old["hump1_bw"])


def test_the_pre_swing_limit_and_the_shared_trunk_walk_where_the_soft_landing_gains_fall() -> None:
    """PRE_SWING_LIMIT_GAINS (SOFT_LANDING_GAINS with max_pre_swing_s 0.2) on TF1's treadmill walk,
    seed 1, whose start pose (a reference-stride hip excursion of 0.777) SOFT_LANDING_GAINS falls
    from at 1.6 s, the trailing prosthetic foot dragging through a 0.42 s pre-swing; and
    SHARED_TRUNK_GAINS on TF1's level ground, seed 0, where both fall at 2.5 s. 20 s each.
    Measured 2026-12-21: treadmill 15 strides, prosthetic stance 0.581, swing peak 45.7 deg at
    70 %, r 0.90 / RMS 9.6 deg against Schwartz, stride CV 4.5 %; level ground 17 strides,
    stance 0.617, toe-off knee 25.9 deg, r 0.90 / RMS 9.0 deg, CV 7.5 %."""
    old = _walk_case("TF1", "treadmill", 1, 20.0, SOFT_LANDING_GAINS)
    new = _walk_case("TF1", "treadmill", 1, 20.0, PRE_SWING_LIMIT_GAINS)
    assert old["walked_s"] < 3.0, old
    assert new["walked_s"] == pytest.approx(20.0, abs=0.01) and new["strides"] >= 14, new
    assert 0.55 <= new["stance"] <= 0.70 and 45.0 <= new["swing_peak_deg"] <= 65.0, new
    assert new["r"] >= 0.85 and new["rms_deg"] <= 12.0 and new["cv_pct"] < 6.0, new

    old = _walk_case("TF1", "level_ground", 0, 20.0, PRE_SWING_LIMIT_GAINS)
    new = _walk_case("TF1", "level_ground", 0, 20.0, SHARED_TRUNK_GAINS)
    assert old["walked_s"] < 3.0, old
    assert new["walked_s"] == pytest.approx(20.0, abs=0.01) and new["strides"] >= 15, new
    assert 0.58 <= new["stance"] <= 0.70 and new["toe_off_knee_deg"] >= 25.0, new  # issue 19's ranges
    assert new["r"] >= 0.88 and new["rms_deg"] <= 12.0, new

def test_the_acceptance_weighted_gains_walk_where_the_shared_trunk_falls() -> None:
    """ACCEPTANCE_WEIGHTED_GAINS on TF2's level ground, seed 2, 20 s, where SHARED_TRUNK_GAINS falls
    at 15.1 s (its swing peak 37.9 deg, stride CV 20 %). Measured 2026-12-21: 16 strides, stance
    0.604, toe-off knee 24.4 deg, swing peak 59.9 deg at 74 %, r 0.95 / RMS 5.5 deg against
    Schwartz, first sound GRF hump 1.71 BW (SHARED_TRUNK_GAINS 2.00), CV 2.5 %."""
    old = _walk_case("TF2", "level_ground", 2, 20.0, SHARED_TRUNK_GAINS)
    new = _walk_case("TF2", "level_ground", 2, 20.0, ACCEPTANCE_WEIGHTED_GAINS)
    assert old["walked_s"] < 18.0, old
    assert new["walked_s"] == pytest.approx(20.0, abs=0.01) and new["strides"] >= 14, new
    # issue 19's ranges for the stance fraction, the swing peak and its timing, r, RMS and the CV
    assert 0.58 <= new["stance"] <= 0.70 and 45.0 <= new["swing_peak_deg"] <= 65.0, new
    assert 66.0 <= new["swing_peak_pct"] <= 76.0 and new["r"] >= 0.9 and new["rms_deg"] <= 12.0, new
    assert 1.0 <= new["cv_pct"] <= 5.0 and new["hump1_bw"] < old["hump1_bw"] - 0.1, new


def test_the_person_reacts_to_the_impedance_in_the_expected_direction() -> None:
    """Issue 19's directions on TF1's treadmill walk with BOTH_TASKS_GAINS (seed 0, 15 s, the
    FSM's stride features from stride 3): STF K +1 Nm/deg lowers the STF peak, SWF theta_e
    -5 deg lowers the swing peak, SWE C +0.005 Nms/deg lengthens SWE (the test asserts the
    signs; the peaks by more than 0.5 deg). Measured 2026-12-20, 15 s: 25.7 -> 23.5 deg,
    63.1 -> 61.3 deg, 26.9 -> 27.2 % of the stride (30 s, benchmarks/plant_physiology.py
    --reactive-gains both_tasks --directions: 26.6 -> 23.8, 63.2 -> 61.1, 26.5 -> 27.0)."""
    def features(phase: int, column: int, change: float) -> tuple[np.ndarray, np.ndarray]:
        impedance = PUBLISHED_IMPEDANCE.copy()
        impedance[phase, column] += change
        _, log = walk("TF1", "treadmill", 15.0, seed=0, person="reactive",
                      impedance=ImpedanceSet.from_array(impedance), reactive_gains=BOTH_TASKS_GAINS)
        assert log.fell_at is None, (phase, column, change, log.fell_at)
        P, D, n = average_features(log.strides[2:])
        assert n >= 8, n
        return P, D

    P, D = features(0, 0, 0.0)
    assert features(0, 0, 1.0)[0][0] < P[0] - 0.5
    assert features(2, 1, -5.0)[0][2] < P[2] - 0.5
    assert features(3, 2, 0.005)[1][3] > D[3]


def test_the_level_ground_mechanisms_act_as_documented() -> None:
    """ReactiveGains' level-ground fields, on one step of TF1's person (80 kg, residual limb 0.55
    of the thigh: residual hip 110 Nm, sound hip 200 Nm) in prosthetic loading response, the trunk
    leaning 17 deg beyond its target and the prosthetic knee flexed 29 deg: the residual hip's
    demand is beyond its strength. sound_hip_trunk_share moves that excess to the sound hip;
    lean_speed_gain lowers the trunk's torque when faster than the speed target;
    sound_swing_hip_limit caps the sound swing hip at a share of the residual hip's strength."""
    def torques(gains, state=(LegState.PRE_SWING, LegState.STANCE), vx=1.0, hip_strength=2.5):
        person = ReactivePerson(80.0, 0.55, 0.43, 0.43, 0.43, 1.0,
                                dataclasses.replace(gains, hip_strength_nm_per_kg=hip_strength))
        person.state = list(state)
        return person.torques(0.0, vx, gains.lean_target + 0.3, 0.0, (-0.3, 0.3), (0.0, 0.0), (0.1, 0.5),
                              0.0, 0.0, 0.0)

    base = ROBUST_TREADMILL_GAINS
    weak = torques(base)
    assert weak[1] == pytest.approx(-0.55 * 2.5 * 80.0)  # the residual hip at its strength
    strong = torques(base, hip_strength=100.0)  # what the person asks for, unsaturated
    shared = torques(dataclasses.replace(base, sound_hip_trunk_share=1.0))
    assert shared[1] == weak[1] and abs(shared[0]) < 2.5 * 80.0
    # The trunk gets the torque asked for: the sound hip adds the residual hip's excess.
    assert shared[0] + shared[1] == pytest.approx(strong[0] + strong[1])
    assert abs(weak[0] + weak[1] - (strong[0] + strong[1])) > 50.0

    fast = torques(dataclasses.replace(base, lean_speed_gain=0.1), vx=1.5, hip_strength=100.0)
    kp_trunk = base.trunk_stiffness * 80.0
    assert fast[0] + fast[1] == pytest.approx(strong[0] + strong[1] - kp_trunk * 0.1 * 0.5)

    swinging = (LegState.SWING, LegState.STANCE)
    free = torques(base, state=swinging)
    capped = torques(dataclasses.replace(base, sound_swing_hip_limit=0.5), state=swinging)
    assert free[0] == pytest.approx(2.5 * 80.0)  # the sound hip's own strength
    assert capped[0] == pytest.approx(0.5 * 0.55 * 2.5 * 80.0)


def test_the_vault_ends_once_the_prosthetic_knee_is_straight() -> None:
    """ReactiveGains.vault_end_knee, on one step of TF1's person (80 kg) in prosthetic swing past
    the residual lift and before vault_s, the sound foot in stance: with the prosthetic knee
    flexed the sound ankle vaults (drives to vault_ankle); once the knee has extended below
    vault_end_knee it is driven to its stance target for the rest of that swing, even if the
    knee flexes again, and vaults again in the next swing. Off (-inf), the vault lasts vault_s."""
    gains = dataclasses.replace(ACCEPTANCE_WEIGHTED_GAINS, vault_end_knee=0.06)
    kp_ankle = gains.ankle_stiffness * 80.0

    def sound_ankle_torque(person: ReactivePerson, knee: float) -> float:
        return person.torques(0.0, 1.0, gains.lean_target, 0.0, (-0.2, 0.3), (0.0, 0.0), (0.1, knee),
                              0.0, 0.0, 0.0)[3]

    for g, ends in ((gains, True), (dataclasses.replace(gains, vault_end_knee=-np.inf), False)):
        person = ReactivePerson(80.0, 0.55, 0.43, 0.43, 0.43, 1.0, g)
        person.state, person.stance_leg = [LegState.STANCE, LegState.PRE_SWING], ReactivePerson.SOUND
        person.update_contacts(0.001, 800.0, 0.0)  # the prosthetic toe-off
        assert person.state[1] is LegState.SWING
        person.time_in_state = [1.0, g.residual_lift_s + 0.01]  # the sound leg past its loading response
        assert person.time_in_state[1] < g.vault_s
        assert sound_ankle_torque(person, 0.5) == pytest.approx(kp_ankle * g.vault_ankle)
        straight = sound_ankle_torque(person, 0.02)
        assert straight == pytest.approx(kp_ankle * (g.stance_ankle if ends else g.vault_ankle))
        assert sound_ankle_torque(person, 0.2) == pytest.approx(straight)  # the vault stays ended
        person.state[1] = LegState.PRE_SWING  # the next swing vaults again
        person.update_contacts(0.001, 800.0, 0.0)
        person.time_in_state = [1.0, g.residual_lift_s + 0.01]
        assert sound_ankle_torque(person, 0.2) == pytest.approx(kp_ankle * g.vault_ankle)


def test_the_terminal_extension_gains_load_the_prosthesis_after_a_straight_knee() -> None:
    """TERMINAL_EXTENSION_GAINS on AB2's treadmill walk (seed 0, 20 s), against the same gains with
    the vault ending at vault_s only (vault_end_knee -inf). Measured 2026-12-21: prosthetic stance
    0.556 (0.532), the knee's stance maximum at 26 % of the cycle (at 0 %: the knee landed
    flexed and only extended), first sound GRF hump 1.14 BW (2.09), r 0.97 (0.92) against
    Schwartz, knee at heel strike 13.1 deg (13.8); ACCEPTANCE_WEIGHTED_GAINS: 0.529, 0 %, 2.02 BW,
    0.89, 14.5 deg."""
    new = _walk_case("AB2", "treadmill", 0, 20.0, TERMINAL_EXTENSION_GAINS)
    old = _walk_case("AB2", "treadmill", 0, 20.0,
                     dataclasses.replace(TERMINAL_EXTENSION_GAINS, vault_end_knee=-np.inf))
    for walked in (new, old):
        assert walked["walked_s"] == pytest.approx(20.0, abs=0.01) and walked["strides"] >= 14, walked
    assert new["stance"] > old["stance"] + 0.015, (new["stance"], old["stance"])
    assert old["stance_max_pct"] == 0.0 and new["stance_max_pct"] >= 10.0, (new, old)
    assert new["hump1_bw"] < old["hump1_bw"] - 0.5 and new["hump1_bw"] <= 1.4, (new, old)  # issue 19's range
    assert new["r"] >= 0.95 > old["r"] and new["landing_knee_deg"] < old["landing_knee_deg"], (new, old)


def test_the_residual_lift_is_held_while_the_prosthetic_shank_swings_back() -> None:
    """ReactiveGains.residual_lift_hold_s, on one step of TF1's person (80 kg) in prosthetic swing
    just past residual_lift_s, the sound foot in stance, the thigh at its placement target: while
    the shank still swings backward (the thigh's rate less the knee's below 0) the residual hip
    keeps the lifted target; once the shank swings forward the lift ends (the hip returns to the
    placement target and adds the late-swing knee guard) and stays ended in that swing; it ends
    anyway at residual_lift_s + residual_lift_hold_s, and the next swing is held again. Off (0),
    the lift ends at residual_lift_s. A small lift (0.05 rad) keeps the torques below the residual
    hip's strength (110 Nm)."""
    gains = dataclasses.replace(TERMINAL_EXTENSION_GAINS, residual_lift_hold_s=0.1, residual_swing_lift=0.05)
    kp = gains.hip_stiffness * 80.0
    kd = kp * gains.hip_damping_time
    lifted = kp * 0.05 - kd * 0.1
    lowered = -kd * 0.1 - gains.swing_knee_guard * 80.0 * 0.1

    def residual_hip(person: ReactivePerson, knee_rate: float) -> float:
        # vx at the speed target and c_d 0: the placement target is swing_hip; thigh rate 0.1 rad/s.
        return person.torques(0.0, 1.0, gains.lean_target, 0.0, (-0.2, gains.swing_hip), (0.0, 0.1),
                              (0.1, 0.1), 0.0, 0.0, 0.0, knee_rate)[1]

    back, forward = 0.3, -0.3  # knee rates [rad/s]: the shank at -0.2 and +0.4 rad/s
    for g, held in ((gains, True), (dataclasses.replace(gains, residual_lift_hold_s=0.0), False)):
        person = ReactivePerson(80.0, 0.55, 0.43, 0.43, 0.43, 1.0, g)
        person.state, person.stance_leg = [LegState.STANCE, LegState.PRE_SWING], ReactivePerson.SOUND
        person.update_contacts(0.001, 800.0, 0.0)  # the prosthetic toe-off
        assert person.state[1] is LegState.SWING
        person.time_in_state = [1.0, g.residual_lift_s + 0.01]
        assert residual_hip(person, back) == pytest.approx(lifted if held else lowered)
        assert residual_hip(person, forward) == pytest.approx(lowered)  # the shank swings forward
        assert residual_hip(person, back) == pytest.approx(lowered)  # the lift stays ended
        person.state[1] = LegState.PRE_SWING  # the next swing
        person.update_contacts(0.001, 800.0, 0.0)
        person.time_in_state = [1.0, g.residual_lift_s + 0.01]
        assert residual_hip(person, back) == pytest.approx(lifted if held else lowered)
        person.time_in_state = [1.0, g.residual_lift_s + g.residual_lift_hold_s + 0.01]
        assert residual_hip(person, back) == pytest.approx(lowered)  # past the hold
