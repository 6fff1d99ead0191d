"""Training of PPO+IL (stable-baselines3) and PPO-CMA+IL on the walking environment.

``train(agent, steps, seed, out)`` writes, in ``out``:

* ``progress.csv``: one row per iteration (rollout): environment steps so far, wall
  time, episodes finished, their mean return and duration [s], the mean angle RMSE
  to the reference [deg] over the iteration's steps, the mean absolute torque of each
  actuator [Nm] and their sum (the thesis's Tables V-VII, per iteration);
* ``model.zip`` (PPO) or ``model.pt`` (PPO-CMA) and the configurations used.

SB3 collects whole rollouts, so PPO runs ``steps`` rounded up to a multiple of
``n_steps``; PPO-CMA's last iteration is shortened to end at ``steps``.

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

from drl_agents.env import ACTUATOR_NAMES, CONTROL_DT_S, MAX_EPISODE_S, EnvConfig, TransfemoralWalkEnv
from drl_agents.ppo_cma import PpoCma, PpoCmaConfig, collect

CONFIG_DIR = resources.files("drl_agents") / "config"
AGENTS = ("ppo", "ppo-cma")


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
    n_steps: int = Field(default=4096, ge=2, description="steps per rollout (Table II leaves it open)")
    learning_rate: float = Field(default=3e-4, gt=0.0, lt=1.0)
    gae_lambda: float = Field(default=0.95, ge=0.0, le=1.0)


def load_ppo_config(path: str | Path | None = None) -> PpoConfig:
    return load_model(PpoConfig, Path(path) if path else Path(str(CONFIG_DIR / "ppo.yaml")))


def load_ppo_cma_config(path: str | Path | None = None) -> PpoCmaConfig:
    return load_model(PpoCmaConfig, Path(path) if path else Path(str(CONFIG_DIR / "ppo_cma.yaml")))


def make_env(config: EnvConfig | None = None) -> gym.Env:
    """The walking environment with its time limit."""
    return gym.wrappers.TimeLimit(TransfemoralWalkEnv(config), round(MAX_EPISODE_S / CONTROL_DT_S))


def make_ppo(env: gym.Env, config: PpoConfig, seed: int, device: str = "auto"):
    """An SB3 PPO agent with the Table II settings."""
    from stable_baselines3 import PPO

    return PPO(
        "MlpPolicy", env, learning_rate=config.learning_rate, n_steps=config.n_steps,
        batch_size=config.batch_size, n_epochs=config.n_epochs, gamma=config.gamma,
        gae_lambda=config.gae_lambda, clip_range=config.clip_range, ent_coef=config.ent_coef,
        target_kl=config.target_kl, use_sde=config.use_sde, seed=seed, device=device, verbose=0,
        policy_kwargs={"net_arch": [config.hidden, config.hidden], "activation_fn": torch.nn.Tanh},
    )


class IterationLog:
    """Accumulates per-step infos of one iteration and writes CSV rows."""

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
        self._return, self._length = 0.0, 0

    def step(self, reward: float, done: bool, info: dict[str, Any]) -> None:
        self.steps += 1
        self.env_steps += 1
        self._return += reward
        self._length += 1
        if "angle_rmse" in info:
            self.angle_rmse.append(info["angle_rmse"])
        self.torque += info["actuator_torque_nm"]
        if done:
            self.returns.append(self._return)
            self.lengths.append(self._length)
            self._return, self._length = 0.0, 0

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
        # Finished episodes only count in the iteration they end in; an open one carries on.
        return row

    def close(self) -> None:
        self.file.close()


def _train_ppo(env: gym.Env, steps: int, seed: int, out: Path, log: IterationLog) -> Path:
    from stable_baselines3.common.callbacks import BaseCallback

    config = load_ppo_config()
    (out / "ppo.yaml").write_text(yaml.safe_dump(config.model_dump()))

    class Logger(BaseCallback):
        def _on_step(self) -> bool:
            for reward, done, info in zip(self.locals["rewards"], self.locals["dones"], self.locals["infos"],
                                          strict=True):
                log.step(float(reward), bool(done), info)
            return True

        def _on_rollout_end(self) -> None:
            log.end_iteration()

    agent = make_ppo(env, config, seed)
    agent.learn(total_timesteps=steps, callback=Logger())
    path = out / "model.zip"
    agent.save(path)
    return path


def _train_ppo_cma(env: gym.Env, steps: int, seed: int, out: Path, log: IterationLog) -> Path:
    config = load_ppo_cma_config()
    (out / "ppo_cma.yaml").write_text(yaml.safe_dump(config.model_dump()))
    agent = PpoCma(env.observation_space.shape[0], env.action_space.low, env.action_space.high, config, seed)
    state: dict[str, Any] = {"seed": seed}
    done = 0
    while done < steps:
        n = min(config.steps_per_iteration, steps - done)
        batch = collect(env, agent, n, state, on_step=log.step)
        agent.update(batch)
        log.end_iteration()
        done += n
    path = out / "model.pt"
    agent.save(path)
    return path


def train(agent: str, steps: int, seed: int, out: str | Path, env_config: EnvConfig | None = None,
          echo: Callable[[str], None] | None = print) -> Path:
    """Train ``agent`` ("ppo" or "ppo-cma") for ``steps`` environment steps; returns the model path."""
    if agent not in AGENTS:
        raise ValueError(f"agent must be one of {', '.join(AGENTS)}, got {agent!r}")
    if steps < 1:
        raise ValueError(f"steps must be positive, got {steps}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(seed)
    env_config = env_config or EnvConfig()
    (out / "env.yaml").write_text(yaml.safe_dump(env_config.model_dump()))
    env = make_env(env_config)
    log = IterationLog(out / "progress.csv", echo)
    try:
        runner = _train_ppo if agent == "ppo" else _train_ppo_cma
        return runner(env, steps, seed, out, log)
    finally:
        log.close()
        env.close()
