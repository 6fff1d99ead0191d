"""Evaluation of trained agents: the thesis's Tables V-VII over a set of episodes.

``evaluate(run, episodes)`` loads a run folder written by :func:`drl_agents.train.train`
(or one of its checkpoints), runs its policy for ``episodes`` episodes of the run's
environment and returns an :class:`Evaluation`:

* Table V: mean and SD of the episode reward (the sum of the imitation rewards) and of
  the episode duration [s]; beyond the thesis, the distance the pelvis travelled [m]
  and its mean speed [m/s] (against the reference's), which tell walking from standing;
* Table VI: mean absolute difference between each leg joint's angle and the reference
  angle [deg], over every step of every episode, and their sum;
* Table VII: mean absolute torque of each actuator [Nm] (the planar model's muscle
  groups are torque generators, so "fibre force" becomes joint torque), and their sum.

Episodes start from the run's initialisation (reference-state initialisation at a
random gait phase by default); episode k is reset with seed ``seed + k``, so every
agent evaluated with the same seed starts from the same states. The policy acts with
its mean (``deterministic=True``) unless asked otherwise, as SB3's ``evaluate_policy``.
:func:`random_policy` gives the baseline that the thesis's agents are judged against.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from drl_agents.body import LEG_JOINTS
from drl_agents.env import (
    ACTUATOR_NAMES,
    CONTROL_DT_S,
    OBS_GROUND_FORCE,
    OBS_JOINT_ANGLES,
    EnvConfig,
)
from drl_agents.train import CHECKPOINTS, load_env_config_of, make_env, vecnormalize_of

Policy = Callable[[np.ndarray], np.ndarray]


@dataclass
class EpisodeTrace:
    """One evaluated episode.

    Attributes
    ----------
    reward : float
        Sum of the step rewards.
    duration_s : float
        Simulated time until the fall or the time limit [s].
    fall_reason : str or None
        Why it ended (``TransfemoralWalkEnv.fall_reason``), None at the time limit.
    distance_m : float
        Fore-aft distance the pelvis travelled [m], forward positive.
    phase : numpy.ndarray, shape (T,)
        Reference gait phase (prosthetic heel strike at 0) after each step.
    angles, angle_errors : numpy.ndarray, shape (T, 6)
        Leg joint angles and their difference to the reference [rad], in
        :data:`~drl_agents.body.LEG_JOINTS` order.
    ground_force : numpy.ndarray, shape (T, 4)
        Ground reaction forces [body weights]: sound fore-aft, vertical, prosthetic
        fore-aft, vertical.
    torque : numpy.ndarray, shape (T, 10)
        Mean absolute actuator torque over each control step [Nm], in
        :data:`~drl_agents.env.ACTUATOR_NAMES` order.
    """

    reward: float
    duration_s: float
    fall_reason: str | None
    distance_m: float
    phase: np.ndarray
    angles: np.ndarray
    angle_errors: np.ndarray
    ground_force: np.ndarray
    torque: np.ndarray


@dataclass
class Evaluation:
    """Tables V-VII of one agent, with the episodes they come from."""

    name: str
    episodes: list[EpisodeTrace] = field(repr=False)

    @property
    def rewards(self) -> np.ndarray:
        return np.array([e.reward for e in self.episodes])

    @property
    def durations_s(self) -> np.ndarray:
        return np.array([e.duration_s for e in self.episodes])

    @property
    def distances_m(self) -> np.ndarray:
        return np.array([e.distance_m for e in self.episodes])

    @property
    def angle_difference_deg(self) -> np.ndarray:
        """Table VI: mean |angle - reference| per leg joint over all steps [deg], shape (6,)."""
        return np.degrees(np.abs(np.concatenate([e.angle_errors for e in self.episodes])).mean(axis=0))

    @property
    def actuator_torque_nm(self) -> np.ndarray:
        """Table VII: mean absolute torque per actuator over all steps [Nm], shape (10,)."""
        return np.concatenate([e.torque for e in self.episodes]).mean(axis=0)

    def angle_profiles(self, bins: int = 50) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Leg joint angles and the reference by gait phase (Fig. 5), means over all steps.

        Returns the bin centres (bins,) [gait fraction], the angles and the reference
        angles (bins, 6) [deg]; NaN where a bin is empty.
        """
        phase = np.concatenate([e.phase for e in self.episodes])
        angles = np.degrees(np.concatenate([e.angles for e in self.episodes]))
        errors = np.degrees(np.concatenate([e.angle_errors for e in self.episodes]))
        centres, mean = phase_profile(angles, phase, bins)
        return centres, mean, phase_profile(angles - errors, phase, bins)[1]

    def summary(self) -> dict[str, float]:
        """The tables' numbers, flat (for JSON)."""
        row = {"episodes": len(self.episodes),
               "reward_mean": float(self.rewards.mean()), "reward_sd": float(self.rewards.std()),
               "duration_mean_s": float(self.durations_s.mean()),
               "duration_sd_s": float(self.durations_s.std()),
               "falls": sum(e.fall_reason is not None for e in self.episodes),
               "distance_mean_m": float(self.distances_m.mean()),
               "speed_mean_m_s": float((self.distances_m / self.durations_s).mean())}
        row.update({f"{joint}_deg": float(v) for joint, v in zip(LEG_JOINTS, self.angle_difference_deg,
                                                                 strict=True)})
        row["angle_sum_deg"] = float(self.angle_difference_deg.sum())
        row.update({f"{name}_nm": float(v) for name, v in zip(ACTUATOR_NAMES, self.actuator_torque_nm,
                                                              strict=True)})
        row["actuator_sum_nm"] = float(self.actuator_torque_nm.sum())
        return row


def resolve_run(path: str | Path) -> tuple[Path, Path]:
    """The run folder and the model file of ``path``: a run folder (its final model) or a
    checkpoint file in its ``checkpoints/``."""
    path = Path(path)
    if path.is_file():
        run = path.parent.parent if path.parent.name == CHECKPOINTS else path.parent
        return run, path
    if not (path / "run.yaml").is_file():
        raise FileNotFoundError(f"{path} is not a training run: no run.yaml (written by kneesim drl train)")
    for name in ("model.zip", "model.pt"):
        if (path / name).is_file():
            return path, path / name
    raise FileNotFoundError(f"{path} holds no model.zip or model.pt: the training did not finish; "
                            f"evaluate one of {path / CHECKPOINTS} instead")


def load_policy(path: str | Path, deterministic: bool = True) -> tuple[Policy, str, EnvConfig]:
    """The policy of a run or checkpoint: ``policy(obs) -> action`` for one observation (42,).

    Returns the policy, the run's algorithm and its environment settings. A PPO policy
    acts in [-1, 1]: run it in ``make_env(config, rescale_actions=True)``, as it was trained.
    """
    run, model = resolve_run(path)
    algo = yaml.safe_load((run / "run.yaml").read_text())["algo"]
    env_config = load_env_config_of(run)
    if algo == "ppo":
        from stable_baselines3 import PPO
        from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

        agent = PPO.load(model, device="cpu")
        scaling = vecnormalize_of(model)
        if scaling is None:
            def normalize(obs: np.ndarray) -> np.ndarray:
                return obs
        else:
            envs = DummyVecEnv([lambda: make_env(env_config, rescale_actions=True)])
            normalize = VecNormalize.load(str(scaling), envs).normalize_obs

        def policy(obs: np.ndarray) -> np.ndarray:
            return agent.predict(normalize(obs[None]), deterministic=deterministic)[0][0]
    else:
        import torch

        from drl_agents.ppo_cma import PpoCma, PpoCmaConfig

        state = torch.load(model, map_location="cpu", weights_only=False)
        env = make_env(env_config)
        space = env.action_space
        cma = PpoCma(env.observation_space.shape[0], space.low, space.high,
                     PpoCmaConfig(**state["config"]), device="cpu")
        env.close()
        cma.load(model)

        def policy(obs: np.ndarray) -> np.ndarray:
            return cma.act(obs[None], deterministic=deterministic)[0]
    return policy, algo, env_config


def random_policy(seed: int = 0, env_config: EnvConfig | None = None) -> Policy:
    """Uniform random actions in the action bounds."""
    env = make_env(env_config)
    low, high = env.action_space.low, env.action_space.high
    env.close()
    rng = np.random.default_rng(seed)
    return lambda obs: rng.uniform(low, high).astype(np.float32)


def run_episodes(policy: Policy, episodes: int, seed: int = 1000, env_config: EnvConfig | None = None,
                 rescale_actions: bool = False) -> list[EpisodeTrace]:
    """Run ``policy`` for ``episodes`` episodes; episode k starts from ``reset(seed=seed + k)``.

    ``rescale_actions``: the policy acts in [-1, 1] (PPO's, see :func:`load_policy`).
    """
    if episodes < 1:
        raise ValueError(f"episodes must be positive, got {episodes}")
    env = make_env(env_config, rescale_actions)
    traces = []
    try:
        for k in range(episodes):
            obs, info = env.reset(seed=seed + k)
            start_x, total, reason = info["pelvis_x"], 0.0, None
            phase, angles, errors, force, torque = [], [], [], [], []
            while True:
                obs, reward, terminated, truncated, info = env.step(policy(obs))
                total += float(reward)
                phase.append(info["phase"])
                angles.append(obs[OBS_JOINT_ANGLES])
                errors.append(info["angle_error_rad"])
                force.append(obs[OBS_GROUND_FORCE])
                torque.append(info["actuator_torque_nm"])
                if terminated or truncated:
                    reason = info["fall_reason"]
                    break
            traces.append(EpisodeTrace(total, len(phase) * CONTROL_DT_S, reason, info["pelvis_x"] - start_x,
                                       np.array(phase),
                                       np.array(angles, dtype=np.float64), np.array(errors),
                                       np.array(force, dtype=np.float64), np.array(torque)))
    finally:
        env.close()
    return traces


def evaluate(path: str | Path, episodes: int = 50, seed: int = 1000, deterministic: bool = True,
             name: str | None = None) -> Evaluation:
    """Tables V-VII of the run or checkpoint at ``path`` over ``episodes`` episodes."""
    policy, algo, env_config = load_policy(path, deterministic)
    label = name or f"{'PPO+IL' if algo == 'ppo' else 'PPO-CMA+IL'} ({Path(path).name})"
    return Evaluation(label, run_episodes(policy, episodes, seed, env_config, rescale_actions=algo == "ppo"))


def format_tables(evaluations: list[Evaluation], reference_speed_m_s: float | None = None) -> str:
    """Tables V, VI and VII as Markdown, one row per evaluation."""
    speed = f" (reference {reference_speed_m_s:.2f})" if reference_speed_m_s else ""
    lines = ["Table V: episode reward and duration (mean and SD), falls, distance and speed", "",
             "| agent | episodes | reward | reward SD | duration [s] | duration SD [s] | falls | "
             f"distance [m] | speed [m/s]{speed} |",
             "|---|---|---|---|---|---|---|---|---|"]
    for ev in evaluations:
        s = ev.summary()
        lines.append(f"| {ev.name} | {s['episodes']} | {s['reward_mean']:.2f} | {s['reward_sd']:.2f} | "
                     f"{s['duration_mean_s']:.3f} | {s['duration_sd_s']:.3f} | {s['falls']} | "
                     f"{s['distance_mean_m']:.2f} | {s['speed_mean_m_s']:.2f} |")
    joints = [j.replace("_", " ") for j in LEG_JOINTS]
    lines += ["", "Table VI: mean absolute difference to the reference angle [deg]", "",
              "| agent | " + " | ".join(joints) + " | sum |", "|---" * (len(joints) + 2) + "|"]
    for ev in evaluations:
        values = ev.angle_difference_deg
        lines.append(f"| {ev.name} | " + " | ".join(f"{v:.1f}" for v in values) + f" | {values.sum():.1f} |")
    actuators = [a.replace("_", " ") for a in ACTUATOR_NAMES]
    lines += ["", "Table VII: mean absolute actuator torque [Nm]", "",
              "| actuator | " + " | ".join(ev.name for ev in evaluations) + " |",
              "|---" * (len(evaluations) + 1) + "|"]
    for k, actuator in enumerate(actuators):
        lines.append(f"| {actuator} | " + " | ".join(f"{ev.actuator_torque_nm[k]:.1f}" for ev in evaluations)
                     + " |")
    lines.append("| **sum** | " + " | ".join(f"{ev.actuator_torque_nm.sum():.1f}" for ev in evaluations) + " |")
    return "\n".join(lines) + "\n"


def phase_profile(values: np.ndarray, phase: np.ndarray, bins: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """Mean of ``values`` (T, k) in ``bins`` equal bins of the gait phase; NaN where a bin is empty.

    Returns the bin centres (bins,) [gait fraction] and the means (bins, k).
    """
    index = np.minimum((phase * bins).astype(int), bins - 1)
    means = np.full((bins, values.shape[1]), math.nan)
    for b in range(bins):
        inside = index == b
        if inside.any():
            means[b] = values[inside].mean(axis=0)
    return (np.arange(bins) + 0.5) / bins, means
