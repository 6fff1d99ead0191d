"""The deep-RL walking environment (issue 6): API, reward, initialisation, actuators, termination."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium", reason="needs the drl extra: pip install -e '.[drl]'")

from drl_agents.env import CONTROL_DT_S, N_MUSCLES, TransfemoralWalkEnv  # noqa: E402
from drl_agents.reward import imitation_reward  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402


@pytest.fixture(scope="module")
def env():
    env = TransfemoralWalkEnv(init="fixed")
    yield env
    env.close()


@pytest.mark.parametrize("env_id", ["drl_agents/TransfemoralWalk-v0",
                                    "drl_agents/TransfemoralWalkFixedStart-v0"])
def test_registered_ids_pass_env_checker(env_id: str) -> None:
    import drl_agents  # noqa: F401  (registers the ids)

    made = gym.make(env_id)
    assert made.spec.max_episode_steps == round(10.0 / CONTROL_DT_S)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*infinity.*")  # unbounded observations are intended
        check_env(made.unwrapped)
    made.close()


def test_reward_formula_by_hand() -> None:
    """Eq. 1 of the thesis with numbers worked out by hand, with and without the +20 % bonus."""
    pelvis, pelvis_ref = np.array([1.03, 0.86]), np.array([1.00, 0.90])  # errors 0.03, -0.04 m
    angles_ref = np.zeros(7)
    angles = np.array([0.1, -0.2, 0.0, 0.0, 0.3, 0.0, 0.0])
    velocities, velocities_ref = np.array([1.0, -2.0, 0.0, 0.0, 2.0, 0.0]), np.zeros(6)
    # pose RMSE = sqrt((0.03^2 + 0.04^2) / 2) = 0.0353553; angle RMSE = sqrt(0.14 / 7) = 0.1414214;
    # velocity RMSE = sqrt(9 / 6) = 1.2247449.
    pose_term = 0.4 * math.exp(-8 * 0.0353553)  # 0.301455
    imitation = 0.75 * math.exp(-2 * 0.1414214) + 0.25 * math.exp(-0.1 * 1.2247449)  # 0.565228 + 0.221182
    within = imitation_reward(pelvis, pelvis_ref, angles, angles_ref, velocities, velocities_ref,
                              angles[1:], angles_ref[1:])  # all within 25 deg = 0.436 rad
    assert within.bonus
    assert within.reward == pytest.approx(pose_term + 0.6 * 1.2 * imitation, abs=1e-6)
    assert within.reward == pytest.approx(0.301455 + 0.72 * (0.565228 + 0.221182), abs=1e-5)
    outside = angles.copy()
    outside[4] = 0.45  # 25.8 deg from the reference: no bonus
    terms = imitation_reward(pelvis, pelvis_ref, outside, angles_ref, velocities, velocities_ref,
                             outside[1:], angles_ref[1:])
    angle_rmse = math.sqrt((0.01 + 0.04 + 0.2025) / 7)
    assert not terms.bonus
    assert terms.angle_rmse == pytest.approx(angle_rmse)
    assert terms.reward == pytest.approx(
        pose_term + 0.6 * (0.75 * math.exp(-2 * angle_rmse) + 0.25 * math.exp(-0.1 * 1.2247449)), abs=1e-6)


def test_reward_of_a_known_model_state(env: TransfemoralWalkEnv) -> None:
    """The environment computes Eq. 1 from its own state: reference pose, then a perturbed one."""
    env.reset(options={"phase": 0.3})
    ref = env.reference.at(0.0, 0.3)
    # On the reference: only the 1 mm drop clearance differs (pose RMSE 0.001 / sqrt 2).
    assert env.reward_terms().reward == pytest.approx(0.4 * math.exp(-8 * 0.001 / math.sqrt(2)) + 0.72)
    env.set_joint_state("knee_sound", ref.angles[1] + 0.2, ref.velocities[1])
    env.set_joint_state("hip_prosthetic", ref.angles[3] - 0.5, ref.velocities[3] + 3.0)  # 28.6 deg off
    terms = env.reward_terms()
    angle_rmse, velocity_rmse = math.sqrt((0.04 + 0.25) / 7), math.sqrt(9 / 6)
    assert not terms.bonus
    assert terms.reward == pytest.approx(
        0.4 * math.exp(-8 * 0.001 / math.sqrt(2))
        + 0.6 * (0.75 * math.exp(-2 * angle_rmse) + 0.25 * math.exp(-0.1 * velocity_rmse)), rel=1e-9)


@pytest.mark.parametrize("phase", [0.0, 0.25, 0.6, 0.85])
def test_reference_state_initialisation(env: TransfemoralWalkEnv, phase: float) -> None:
    obs, info = env.reset(options={"phase": phase})
    terms = env.reward_terms()
    assert terms.angle_rmse < 1e-9 and terms.velocity_rmse < 1e-9
    assert terms.pose_rmse < 1e-3
    np.testing.assert_allclose(obs[6:12], env.reference.at(0.0, phase).angles, atol=1e-6)
    # The lower foot stands on the ground: the model's geometry matches the reference height.
    soles = [env._p.getAABB(env._body, foot)[0][2] for foot in env._feet]
    assert -0.005 < min(soles) < 0.005, soles


def test_random_reference_init_draws_phases() -> None:
    env = TransfemoralWalkEnv(init="reference")
    phases = [env.reset(seed=s)[1]["phase"] for s in range(6)]
    again = env.reset(seed=3)[1]["phase"]
    env.close()
    assert len(set(np.round(phases, 6))) == 6
    assert again == phases[3]


def test_activation_follows_first_order_dynamics(env: TransfemoralWalkEnv) -> None:
    """Step responses of the activation states (obs 22-31) against a(t) = u + (a0 - u) exp(-t / tau)."""
    env.reset(options={"phase": 0.0})
    up = np.ones(10, dtype=np.float32)
    up[N_MUSCLES:] = -1.0
    response = []
    for _ in range(4):
        obs, *_ = env.step(up)
        response.append(obs[22:32].astype(float))
    response = np.array(response)
    t = CONTROL_DT_S * np.arange(1, 5)
    # Measured time constants from the rise: tau = -t / ln(1 - |a|).
    tau = -t[:, None] / np.log(1.0 - np.abs(response))
    np.testing.assert_allclose(tau[:, :N_MUSCLES], env.config.activation_tau_s, rtol=1e-4)
    np.testing.assert_allclose(tau[:, N_MUSCLES:], env.config.actuator_tau_s, rtol=1e-4)
    a0 = response[-1]
    obs, *_ = env.step(np.zeros(10, dtype=np.float32))
    decay = obs[22:32] / a0
    cfg = env.config
    np.testing.assert_allclose(decay[:N_MUSCLES], math.exp(-CONTROL_DT_S / cfg.deactivation_tau_s), rtol=1e-4)
    np.testing.assert_allclose(decay[N_MUSCLES:], math.exp(-CONTROL_DT_S / cfg.actuator_tau_s), rtol=1e-4)


def test_actuator_torque_follows_activation(env: TransfemoralWalkEnv) -> None:
    env.reset(options={"phase": 0.0})
    action = np.zeros(10, dtype=np.float32)
    action[8] = 0.5  # knee command
    _, _, _, _, info = env.step(action)
    a = env.activation[8]
    # The step's mean torque lies between the first and last substep's activations times the limit.
    assert 0.0 < info["actuator_torque_nm"][8] <= a * env.subject.prosthesis.torque_limit_nm
    assert np.all(info["actuator_torque_nm"][:8] == 0.0)


def test_termination_at_the_height_threshold(env: TransfemoralWalkEnv) -> None:
    """Relaxed muscles: the model sinks; the episode ends on the first step below 0.6 x leg length."""
    env.reset(options={"phase": 0.7})
    heights = []
    for _ in range(400):
        _, _, terminated, truncated, info = env.step(np.zeros(10, dtype=np.float32))
        heights.append(info["pelvis_height"])
        if terminated:
            break
    assert terminated and info["fall_reason"] == "pelvis_height"
    assert env.fall_height == pytest.approx(0.6 * env.anthro.leg_length)
    assert heights[-1] < env.fall_height <= min(heights[:-1])


def test_non_finite_action_is_rejected(env: TransfemoralWalkEnv) -> None:
    env.reset(options={"phase": 0.0})
    before = env.rejected_actions
    action = np.full(10, np.nan, dtype=np.float32)
    obs, reward, *_ , info = env.step(action)
    assert env.rejected_actions == before + 1 and info["rejected_actions"] == before + 1
    assert np.all(np.isfinite(obs)) and math.isfinite(reward)
    with pytest.raises(ValueError, match="phase"):
        env.reset(options={"phase": 1.5})
