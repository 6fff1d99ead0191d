"""Training of PPO+IL (stable-baselines3) and PPO-CMA+IL on the walking environment.

``train(algo, steps, seed, out)`` writes, in ``out``:

* ``run.yaml``: the algorithm, steps, seed and number of environments;
* ``progress.csv``: one row per iteration (rollout): environment steps so far, wall
  time, episodes finished, their mean return and duration [s], the mean angle RMSE
  to the reference [deg] over the iteration's steps, the mean absolute torque of each
  actuator [Nm] and their sum (the thesis's Tables V-VII, per iteration);
* ``checkpoints/``: the model every ``checkpoint_every`` environment steps;
* ``model.zip`` (PPO, with ``vecnormalize.pkl``, its observation and reward scaling)
  or ``model.pt`` (PPO-CMA), and the configurations used.

PPO acts in [-1, 1], rescaled to the action bounds (:func:`make_env`); PPO-CMA's mean
network is squashed into the bounds themselves.

``n_envs`` environments run side by side, in subprocesses when more than one (SB3's
``SubprocVecEnv``); an iteration's steps are shared among them. SB3 collects whole
rollouts, so PPO runs ``steps`` rounded up to a multiple of ``n_steps``; PPO-CMA's last
iteration is shortened to end near ``steps`` (a multiple of ``n_envs``).

Agent settings come from ``config/ppo.yaml`` and ``config/ppo_cma.yaml``.
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
import numpy as np
import torch
import yaml
from gait_sim.config import StrictModel, load_model
from pydantic import Field
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv

from drl_agents.env import ACTUATOR_NAMES, CONTROL_DT_S, MAX_EPISODE_S, EnvConfig, TransfemoralWalkEnv
from drl_agents.ppo_cma import PpoCma, PpoCmaConfig, collect

CONFIG_DIR = resources.files("drl_agents") / "config"
ALGOS = ("ppo", "ppo-cma")
CHECKPOINTS = "checkpoints"


class PpoConfig(StrictModel):
    """SB3 PPO settings: the thesis's Table II (and what SB3 needs beyond it)."""

    hidden: int = Field(default=312, ge=1, description="2 hidden layers of this size")
    activation: Literal["tanh"] = "tanh"
    clip_range: float = Field(default=0.2, gt=0.0, lt=1.0)
    batch_size: int = Field(default=512, ge=2, description="minibatch size")
    n_epochs: int = Field(default=4, ge=1, description="PPO optimisations per epoch")
    ent_coef: float = Field(default=0.01, ge=0.0)
    gamma: float = Field(default=0.999, gt=0.0, le=1.0)
    target_kl: float = Field(default=0.9, gt=0.0, description="Table II's delta: bound on the policy update")
    use_sde: bool = Field(default=False, description="gSDE exploration (Table II's parameter noise)")
    n_steps: int = Field(default=2048, ge=2, description="steps per rollout (Table II leaves it open)")
    learning_rate: float = Field(default=3e-4, gt=0.0, lt=1.0)
    gae_lambda: float = Field(default=0.95, ge=0.0, le=1.0)
    log_std_init: float = Field(default=-1.0, ge=-5.0, le=1.0,
                                description="initial log sd of the Gaussian policy (SB3's default 0)")
    normalize_observations: bool = Field(default=True, description="SB3 VecNormalize running obs scaling")
    normalize_rewards: bool = Field(default=True, description="VecNormalize return scaling")


def load_ppo_config(path: str | Path | None = None) -> PpoConfig:
    return load_model(PpoConfig, Path(path) if path else Path(str(CONFIG_DIR / "ppo.yaml")))


def load_ppo_cma_config(path: str | Path | None = None) -> PpoCmaConfig:
    return load_model(PpoCmaConfig, Path(path) if path else Path(str(CONFIG_DIR / "ppo_cma.yaml")))


def make_env(config: EnvConfig | None = None, rescale_actions: bool = False) -> gym.Env:
    """The walking environment with its time limit.

    ``rescale_actions`` maps actions from [-1, 1] to the environment's bounds (gymnasium's
    ``RescaleAction``), so that a Gaussian policy centred at 0 starts mid-range: the
    muscle excitations' range is [0, 1], where an unscaled SB3 policy starts at 0 with
    half of its samples clipped to it (SB3's advice: normalise the action space).
    """
    env = gym.wrappers.TimeLimit(TransfemoralWalkEnv(config), round(MAX_EPISODE_S / CONTROL_DT_S))
    return gym.wrappers.RescaleAction(env, np.float32(-1.0), np.float32(1.0)) if rescale_actions else env


def make_vec_envs(config: EnvConfig, n_envs: int, seed: int, rescale_actions: bool = False) -> VecEnv:
    """``n_envs`` monitored walking environments, in subprocesses when more than one.

    Environment i is seeded with ``seed + i``.
    """
    vec_env_cls = SubprocVecEnv if n_envs > 1 else DummyVecEnv
    return make_vec_env(make_env, n_envs=n_envs, seed=seed, vec_env_cls=vec_env_cls,
                        env_kwargs={"config": config, "rescale_actions": rescale_actions})


def make_ppo(env: gym.Env | VecEnv, config: PpoConfig, seed: int, device: str = "auto"):
    """An SB3 PPO agent with the Table II settings."""
    from stable_baselines3 import PPO

    return PPO(
        "MlpPolicy", env, learning_rate=config.learning_rate, n_steps=config.n_steps,
        batch_size=config.batch_size, n_epochs=config.n_epochs, gamma=config.gamma,
        gae_lambda=config.gae_lambda, clip_range=config.clip_range, ent_coef=config.ent_coef,
        target_kl=config.target_kl, use_sde=config.use_sde, seed=seed, device=device, verbose=0,
        policy_kwargs={"net_arch": [config.hidden, config.hidden], "activation_fn": torch.nn.Tanh,
                       "log_std_init": config.log_std_init},
    )


class IterationLog:
    """Accumulates the per-step infos of one iteration, of all environments, and writes CSV rows.

    Finished episodes are read from SB3's ``Monitor`` (``info["episode"]``: return and
    length), so they are counted in the iteration they end in, from raw rewards.
    """

    FIELDS = (["iteration", "env_steps", "wall_s", "episodes", "mean_return", "mean_duration_s",
               "angle_rmse_deg"] + [f"{name}_nm" for name in ACTUATOR_NAMES] + ["actuator_sum_nm"])

    def __init__(self, path: Path, echo: Callable[[str], None] | None = print) -> None:
        self.file = path.open("w", newline="")
        self.writer = csv.DictWriter(self.file, fieldnames=self.FIELDS)
        self.writer.writeheader()
        self.echo = echo
        self.start = time.perf_counter()
        self.iteration, self.env_steps = 0, 0
        self._reset()

    def _reset(self) -> None:
        self.returns: list[float] = []
        self.lengths: list[int] = []
        self.angle_rmse: list[float] = []
        self.torque = np.zeros(len(ACTUATOR_NAMES))
        self.steps = 0

    def step(self, done: bool, info: dict[str, Any]) -> None:
        self.steps += 1
        self.env_steps += 1
        if "angle_rmse" in info:
            self.angle_rmse.append(info["angle_rmse"])
        self.torque += info["actuator_torque_nm"]
        if done:
            self.returns.append(float(info["episode"]["r"]))
            self.lengths.append(int(info["episode"]["l"]))

    def end_iteration(self) -> dict[str, float]:
        torque = self.torque / max(self.steps, 1)
        row: dict[str, float] = {
            "iteration": self.iteration, "env_steps": self.env_steps,
            "wall_s": round(time.perf_counter() - self.start, 2), "episodes": len(self.returns),
            "mean_return": float(np.mean(self.returns)) if self.returns else math.nan,
            "mean_duration_s": float(np.mean(self.lengths)) * CONTROL_DT_S if self.lengths else math.nan,
            "angle_rmse_deg": math.degrees(float(np.mean(self.angle_rmse))) if self.angle_rmse else math.nan,
            "actuator_sum_nm": float(torque.sum()),
        }
        row.update({f"{name}_nm": float(v) for name, v in zip(ACTUATOR_NAMES, torque, strict=True)})
        self.writer.writerow(row)
        self.file.flush()
        if self.echo:
            rate = self.env_steps / max(row["wall_s"], 1e-9)
            self.echo(f"iter {row['iteration']:4d}  steps {row['env_steps']:8d}  "
                      f"episodes {row['episodes']:4d}  "
                      f"return {row['mean_return']:8.2f}  duration {row['mean_duration_s']:6.3f} s  "
                      f"angle RMSE {row['angle_rmse_deg']:5.1f} deg  {rate:6.0f} steps/s")
        self.iteration += 1
        self._reset()
        return row

    def close(self) -> None:
        self.file.close()


def _train_ppo(envs: VecEnv, steps: int, seed: int, out: Path, log: IterationLog,
               checkpoint_every: int) -> Path:
    from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
    from stable_baselines3.common.vec_env import VecNormalize

    config = load_ppo_config()
    (out / "ppo.yaml").write_text(yaml.safe_dump(config.model_dump()))
    if config.normalize_observations or config.normalize_rewards:
        envs = VecNormalize(envs, norm_obs=config.normalize_observations,
                            norm_reward=config.normalize_rewards, gamma=config.gamma)

    class Logger(BaseCallback):
        def _on_step(self) -> bool:
            for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
                log.step(bool(done), info)
            return True

        def _on_rollout_end(self) -> None:
            log.end_iteration()

    checkpoints = CheckpointCallback(max(checkpoint_every // envs.num_envs, 1), str(out / CHECKPOINTS),
                                     name_prefix="model", save_vecnormalize=True)
    agent = make_ppo(envs, config, seed)
    agent.learn(total_timesteps=steps, callback=[Logger(), checkpoints])
    path = out / "model.zip"
    agent.save(path)
    if isinstance(envs, VecNormalize):
        envs.save(str(out / "vecnormalize.pkl"))
    return path


def _train_ppo_cma(envs: VecEnv, steps: int, seed: int, out: Path, log: IterationLog,
                   checkpoint_every: int) -> Path:
    config = load_ppo_cma_config()
    (out / "ppo_cma.yaml").write_text(yaml.safe_dump(config.model_dump()))
    agent = PpoCma(envs.observation_space.shape[0], envs.action_space.low, envs.action_space.high, config, seed)
    n_envs = envs.num_envs
    per_env = max(config.steps_per_iteration // n_envs, 1)
    state: dict[str, Any] = {"seed": seed}
    done = next_checkpoint = 0
    (out / CHECKPOINTS).mkdir(exist_ok=True)
    while done < steps:
        n = min(per_env, math.ceil((steps - done) / n_envs))
        batch = collect(envs, agent, n, state, on_step=log.step)
        agent.update(batch)
        log.end_iteration()
        done += n * n_envs
        if done >= next_checkpoint + checkpoint_every:
            next_checkpoint = done - done % checkpoint_every
            agent.save(out / CHECKPOINTS / f"model_{done}_steps.pt")
    path = out / "model.pt"
    agent.save(path)
    return path


def train(algo: str, steps: int, seed: int, out: str | Path, env_config: EnvConfig | None = None,
          n_envs: int = 1, checkpoint_every: int = 100_000,
          echo: Callable[[str], None] | None = print) -> Path:
    """Train ``algo`` ("ppo" or "ppo-cma") for ``steps`` environment steps; returns the model path.

    Parameters
    ----------
    algo : {"ppo", "ppo-cma"}
    steps : int
        Environment steps (0.005 s of simulated time each), all environments together.
    seed : int
        Seeds torch, the agent and the environments (environment i: ``seed + i``).
    out : path
        Folder of the run (module docstring).
    env_config : EnvConfig, optional
        The packaged ``config/env.yaml`` by default.
    n_envs : int
        Environments side by side.
    checkpoint_every : int
        Environment steps between checkpoints.
    echo : callable, optional
        Receives one progress line per iteration; None for quiet.
    """
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {', '.join(ALGOS)}, got {algo!r}")
    for name, value in (("steps", steps), ("n_envs", n_envs), ("checkpoint_every", checkpoint_every)):
        if value < 1:
            raise ValueError(f"{name} must be positive, got {value}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(seed)
    env_config = env_config or EnvConfig()
    (out / "env.yaml").write_text(yaml.safe_dump(env_config.model_dump()))
    (out / "run.yaml").write_text(yaml.safe_dump({"algo": algo, "steps": steps, "seed": seed,
                                                  "n_envs": n_envs}))
    envs = make_vec_envs(env_config, n_envs, seed, rescale_actions=algo == "ppo")
    log = IterationLog(out / "progress.csv", echo)
    try:
        runner = _train_ppo if algo == "ppo" else _train_ppo_cma
        return runner(envs, steps, seed, out, log, checkpoint_every)
    finally:
        log.close()
        envs.close()
