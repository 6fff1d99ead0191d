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

import numpy as np
import pytest
from gait_sim.person import AB1_TREADMILL_GAINS, LegState
from gait_sim.plant import Plant
from gait_sim.subject import load_subject, load_task
from knee_fsm_ic.controller import FsmImpedanceController
from knee_fsm_ic.factory import PUBLISHED_IMPEDANCE
from knee_fsm_ic.impedance import ImpedanceSet
from knee_fsm_ic.settings import load_controller_config
from kneesim.walk import walk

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
