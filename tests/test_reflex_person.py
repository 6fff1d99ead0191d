"""The reflex person (issue 19, gait_sim.reflex): Geyer muscles, neural delays, the plant hook.

The muscle model is checked against values computed by hand from its equations (G06's
constants, shared/reference/gait-models.md section 1); the delay line for exactness; the
plant hook for the invariants issue 19 asks of a physics-driven person (one ground never
moved, no constraint on the trunk). At its literature gains the reflex person falls within
1.6-3.1 s everywhere, so no test asserts a gait there; gait_sim.reflex.SEARCHED_GAINS walk
AB1 and TF1 on level ground (README, "The plant in brief"), which the last test asserts.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from gait_sim.plant import Plant
from gait_sim.reflex import (
    ACTIVATION_TIME_S,
    GLU,
    GLU_R,
    HAM_R,
    HFL_R,
    SOL,
    TA,
    VAS,
    DelayLine,
    MuscleSet,
    ReflexPerson,
    force_length,
    force_velocity,
    inverse_force_velocity,
    tendon_force,
)
from gait_sim.subject import load_subject, load_task
from knee_fsm_ic.controller import FsmImpedanceController
from knee_fsm_ic.impedance import ImpedanceSet
from knee_fsm_ic.settings import load_controller_config
from kneesim.sim.walk import PUBLISHED_IMPEDANCE

from gait_sim import reflex

# Standing: Geyer angles of the sound ankle (90 deg: foot square to the shank), knee and hips.
STANDING = [0.5 * math.pi, math.radians(175.0), math.radians(175.0), math.radians(175.0)]


def test_force_length_is_one_at_optimal_length_and_five_percent_at_its_width() -> None:
    assert force_length(1.0) == pytest.approx(1.0)
    assert force_length(1.0 + reflex.FL_WIDTH) == pytest.approx(0.05)
    assert force_length(1.0 - reflex.FL_WIDTH) == pytest.approx(0.05)
    # Hand-computed: exp(ln 0.05 * (0.28 / 0.56)^3) = 0.05 ** 0.125 = 0.6877.
    assert force_length(1.28) == pytest.approx(0.6877, abs=1e-4)


def test_force_velocity_one_when_isometric_zero_at_max_shortening_and_eccentric_enhanced() -> None:
    assert force_velocity(0.0) == pytest.approx(1.0)
    assert force_velocity(-1.0) == pytest.approx(0.0)
    # Hand-computed: shortening at half v_max, (1 - 0.5) / (1 + 5 * 0.5) = 0.142857.
    assert force_velocity(-0.5) == pytest.approx(0.5 / 3.5)
    # Lengthening at v_max: 1.5 + 0.5 * 0 = N.
    assert force_velocity(1.0) == pytest.approx(1.5)
    # Continuous at 0 from both sides.
    assert force_velocity(1e-9) == pytest.approx(1.0, abs=1e-6)
    for v in np.linspace(-0.99, 0.99, 199):
        assert inverse_force_velocity(force_velocity(v)) == pytest.approx(v, abs=1e-9)


def test_tendon_force_is_zero_below_slack_and_max_at_reference_strain() -> None:
    l_slack = 0.26
    assert tendon_force(0.25, l_slack) == 0.0
    assert tendon_force(l_slack, l_slack) == 0.0
    assert tendon_force(l_slack * 1.04, l_slack) == pytest.approx(1.0)  # F_max
    assert tendon_force(l_slack * 1.02, l_slack) == pytest.approx(0.25)  # a quarter at half strain


def test_the_muscle_step_is_the_documented_equations() -> None:
    """MuscleSet.step writes tendon_force, force_length and inverse_force_velocity out inline:
    one step from a stretched, partly active state agrees with them."""
    muscles = MuscleSet([1.0] * 10, 1e-3)
    muscles.reset(STANDING)
    phi = [STANDING[0] - 0.3, STANDING[1] - 0.5, STANDING[2] - 0.4, STANDING[3] + 0.2]
    muscles.activation = [0.3] * 10
    lengths, _ = muscles.geometry(phi)
    before = list(muscles.l_ce)
    muscles.step(phi, [0.5] * 10)
    for i in range(10):
        l_opt, x = muscles.l_opt[i], before[i] / muscles.l_opt[i] - 1.0
        f_se = tendon_force(lengths[i] - before[i], muscles.l_slack[i])
        assert muscles.force[i] == pytest.approx(f_se * muscles.f_max[i])
        parallel = (x / reflex.FL_WIDTH) ** 2 if x > 0 else 0.0
        buffer = ((x + reflex.FL_WIDTH) / (0.5 * reflex.FL_WIDTH)) ** 2 if x < -reflex.FL_WIDTH else 0.0
        v = inverse_force_velocity((f_se + buffer) / (parallel + 0.3 * force_length(before[i] / l_opt)))
        assert muscles.l_ce[i] - before[i] == pytest.approx(1e-3 * v * muscles.v_max[i] * l_opt, abs=1e-12)
        assert muscles.activation[i] == pytest.approx(0.3 + 0.1 * (0.5 - 0.3))


def test_activation_follows_stimulation_with_a_ten_millisecond_time_constant() -> None:
    dt = 1e-4
    muscles = MuscleSet([1.0] * 10, dt)
    muscles.reset(STANDING, settle_steps=0)
    for _ in range(round(ACTIVATION_TIME_S / dt)):
        muscles.step(STANDING, [1.0] * 10)
    # After one time constant: 1 - (1 - 0.01) / e, to the Euler step's accuracy.
    expected = 1.0 - (1.0 - reflex.PRE_STIMULATION) * math.exp(-1.0)
    np.testing.assert_allclose(muscles.activation, expected, atol=3e-3)


def test_moment_arms_and_lengths_agree_by_virtual_work() -> None:
    """Each link's moment arm (the torque per newton) equals minus its length change per
    radian over rho: the muscle shortens as it turns the joint its way (G06's rho aside)."""
    muscles = MuscleSet([1.0] * 10, 1e-3)
    phi = [a + d for a, d in zip(STANDING, (-0.2, -0.3, -0.4, 0.1), strict=True)]
    lengths, arms = muscles.geometry(phi)
    step = 1e-6
    for k, (muscle, joint, _, _, _, _, rho) in enumerate(reflex.LINKS):
        moved = list(phi)
        moved[joint] += step
        dl = (muscles.geometry(moved)[0][muscle] - lengths[muscle]) / step
        # arms are signed (positive towards larger Geyer angle).
        assert dl == pytest.approx(-rho * arms[k], rel=1e-4, abs=1e-8), reflex.MUSCLE_NAMES[muscle]


def test_a_stimulated_soleus_plantarflexes_and_vasti_extend() -> None:
    muscles = MuscleSet([1.0] * 10, 1e-3)
    muscles.reset(STANDING)
    stimulation = [reflex.PRE_STIMULATION] * 10
    stimulation[SOL] = stimulation[VAS] = 1.0
    for _ in range(100):
        torque = muscles.step(STANDING, stimulation)
    ankle, knee = torque[reflex.ANKLE], torque[reflex.KNEE]
    # Geyer's angles grow in plantarflexion and extension. SOL alone at full force: about
    # F_max * r0 cos(phi - phi_max) = 4000 * 0.05 * cos(-20 deg) = 188 Nm; it is not there
    # after 100 ms, but well on its way and not beyond.
    assert 40.0 < ankle < 200.0
    assert knee > 40.0
    assert muscles.force[TA] < 0.05 * muscles.f_max[TA]


def test_the_residual_hip_has_its_length_fraction_of_the_sound_hip_force() -> None:
    person = ReflexPerson(80.0, 0.55)
    f_max = person.muscles.f_max
    assert f_max[GLU_R] == pytest.approx(0.55 * f_max[GLU])
    assert f_max[HFL_R] == pytest.approx(0.55 * 2000.0)
    assert f_max[HAM_R] == pytest.approx(0.55 * 3000.0)
    assert f_max[SOL] == pytest.approx(4000.0)


def test_the_delay_line_returns_exactly_what_was_pushed_d_steps_ago() -> None:
    line = DelayLine(20)
    for i in range(50):
        line.push([float(i), 2.0 * i, -i])
        for d in (0, 5, 10, 20):
            expected = max(i - d, 0)  # before d pushes: the first value
            assert line.read(d) == [expected, 2 * expected, -expected]


def test_the_plant_walks_the_reflex_person_on_one_fixed_ground_with_a_free_trunk() -> None:
    plant = Plant(load_subject("TF1"), load_task("level_ground"), seed=0, person="reflex")
    assert plant.reactive and plant.reflex and len(plant.grounds) == 1
    p = plant._p
    start = p.getBasePositionAndOrientation(plant.grounds[0])
    muscles = plant._person.muscles
    peak = np.zeros(10)
    for _ in range(1500):
        plant.step(0.0)
        assert p.getNumConstraints() == 0
        peak = np.maximum(peak, muscles.force_norm)
        assert min(muscles.activation) >= reflex.PRE_STIMULATION - 1e-12
        assert max(muscles.activation) <= 1.0
        if plant.truth.fallen:
            break
    assert p.getBasePositionAndOrientation(plant.grounds[0]) == start
    assert np.all(np.isfinite(muscles.l_ce))
    # The muscles act: the stance leg's extensors and both hips carry force.
    for muscle in (SOL, VAS, GLU, GLU_R, HFL_R):
        assert peak[muscle] > 0.05, reflex.MUSCLE_NAMES[muscle]
    assert plant.tether_force == 0.0  # level ground: no handrail
    plant.close()


def test_reflex_gains_are_per_plant() -> None:
    gains = reflex.ReflexGains(trunk_kp=3.0)
    plant = Plant(load_subject("AB1"), load_task("treadmill"), person="reflex", reflex_gains=gains)
    assert plant._person.gains.trunk_kp == 3.0
    assert plant._person.muscles.f_max[HFL_R] == pytest.approx(2000.0)  # AB1: a full-length thigh
    plant.close()


def _step(person: ReflexPerson, grf_sound: float, grf_prosthetic: float, n: int = 1) -> None:
    for _ in range(n):
        person.torques(0.105, 0.0, (0.1, -0.1), 0.1, 0.0, 0.0, grf_sound, grf_prosthetic)


def test_the_trailing_leg_in_double_support_gets_the_swing_initiation() -> None:
    """G06's K_swing: in double support the leg that landed first (trailing) gets HFL + and
    GLU -; a foot off the ground for less than min_flight_s bounced and keeps its stance."""
    person = ReflexPerson(75.0, 0.55)
    person.reset(STANDING)
    weight = person.body_weight
    _step(person, 0.5 * weight, 0.5 * weight, 200)  # past the start's settling
    g = person.gains
    assert person.stimulation[HFL_R] == pytest.approx(g.hip_pre)  # the prosthetic leg leads
    assert person.stimulation[reflex.HFL] >= g.hip_pre + g.swing_init - 1e-12  # the sound leg trails
    # The sound foot bounces (20 ms off): still trailing.
    _step(person, 0.0, weight, 20)
    _step(person, 0.5 * weight, 0.5 * weight, 10)
    assert person.stimulation[reflex.HFL] >= g.hip_pre + g.swing_init - 1e-12
    # It swings (0.3 s) and lands ahead: now the prosthetic leg trails.
    _step(person, 0.0, weight, 300)
    swing_glu = reflex.PRE_STIMULATION + g.glu_force * person.muscles.force_norm[GLU]  # its force 5 ms ago
    assert person.stimulation[GLU] == pytest.approx(swing_glu, abs=0.05)
    _step(person, 0.5 * weight, 0.5 * weight, 10)
    assert person.stimulation[HFL_R] >= g.hip_pre + g.swing_init - 1e-12
    assert person.stimulation[reflex.HFL] < g.hip_pre + g.swing_init


def test_a_loaded_flexed_sound_leg_pushes_into_extension_in_the_plants_senses() -> None:
    """Stance reflexes on a loaded sound leg with a flexed knee and a dorsiflexed ankle: SOL
    and VAS force feedback grow, and the torques, in the plant's senses (flexion and
    dorsiflexion positive), extend the knee and plantarflex the ankle."""
    person = ReflexPerson(75.0, 1.0)
    lean, thighs, knee, ankle = 0.105, (0.3, -0.2), 0.4, 0.2
    person.reset(ReflexPerson.geyer_angles(lean, thighs, knee, ankle))
    weight = person.body_weight
    sol = []
    for _ in range(3):
        for _ in range(200):
            _, _, knee_torque, ankle_torque = person.torques(lean, 0.0, thighs, knee, 0.0, ankle, weight, 0.0)
        sol.append(person.muscles.force_norm[SOL])
    # Positive force feedback with a loop gain of 1.2: SOL's force keeps growing (measured
    # 0.07, 0.14, 0.23 of F_max at 0.2, 0.4, 0.6 s); VAS holds at about 0.17.
    assert sol[0] < sol[1] < sol[2] and sol[2] > 0.15
    assert person.muscles.force_norm[VAS] > 0.1
    assert knee_torque < -20.0
    assert ankle_torque < -20.0


def _walk_searched(subject: str, task: str, seconds: float, seed: int = 0) -> dict[str, object]:
    """Walk the FSM at the published-range impedance with the reflex person at SEARCHED_GAINS;
    its contact landings, progress and the invariants issue 19 asks for."""
    plant = Plant(load_subject(subject), load_task(task), seed=seed, person="reflex",
                  reflex_gains=reflex.SEARCHED_GAINS)
    controller = FsmImpedanceController(load_controller_config(), body_weight_n=plant.body_weight)
    assert controller.set_impedance(ImpedanceSet.from_array(PUBLISHED_IMPEDANCE))[0]
    p, person = plant._p, plant._person
    ground = p.getBasePositionAndOrientation(plant.grounds[0])
    landings: list[tuple[float, int]] = []
    off_since = [0.0, 0.0]
    previous = list(person.contact)
    torque, constraints = 0.0, set()
    for _ in range(round(seconds / plant.dt)):
        torque = controller.step(plant.step(torque))
        constraints.add(p.getNumConstraints())
        for leg in (0, 1):
            if person.contact[leg] and not previous[leg] and plant.t - off_since[leg] > 0.1:
                landings.append((plant.t, leg))  # a landing after a real swing, not a bounce
            elif previous[leg] and not person.contact[leg]:
                off_since[leg] = plant.t
            previous[leg] = person.contact[leg]
        if plant.truth.fallen:
            break
    result = {"t": plant.t, "fallen": plant.truth.fallen, "x": plant._q[0], "landings": landings,
              "ground_moved": p.getBasePositionAndOrientation(plant.grounds[0]) != ground,
              "constraints": constraints, "speed": plant.task.speed_m_s}
    plant.close()
    return result


@pytest.mark.parametrize(("subject", "seed"), [("TF1", 0), ("TF1", 1), ("AB1", 0)])
def test_the_searched_gains_walk_on_level_ground_by_alternating_steps(subject: str, seed: int) -> None:
    """SEARCHED_GAINS walk TF1 and AB1 on level ground (measured 2026-12-20, 10 s: 17-18
    landings, 15-17 of them after the other foot's, 14.0-15.5 m), one fixed ground, no
    constraint. The gains are fragile (gait_sim.reflex.SEARCHED_GAINS): re-measure after any
    change to the person, the body or the controller, and do not lower the bar silently."""
    result = _walk_searched(subject, "level_ground", 10.0, seed)
    assert not result["fallen"]
    legs = [leg for _, leg in result["landings"]]
    alternating = sum(a != b for a, b in zip(legs[:-1], legs[1:], strict=True))
    assert alternating >= 13, legs
    assert result["x"] > 12.0  # [m] in 10 s at a self-selected 1.0 m/s mean
    assert not result["ground_moved"] and result["constraints"] == {0}
