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
from kneesim_core.config import StrictModel, load_model, validate_mapping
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
    length), so they are counted in the iteration they end in, from raw rewards. A
    resumed run appends to its ``progress.csv`` from ``iteration`` and ``env_steps`` on;
    ``wall_s`` counts from the start of this process.
    """

    FIELDS = (["iteration", "env_steps", "wall_s", "episodes", "mean_return", "mean_duration_s",
               "angle_rmse_deg"] + [f"{name}_nm" for name in ACTUATOR_NAMES] + ["actuator_sum_nm"])

    def __init__(self, path: Path, echo: Callable[[str], None] | None = print, iteration: int = 0,
                 env_steps: int = 0) -> None:
        append = iteration > 0 and path.is_file()
        self.file = path.open("a" if append else "w", newline="")
        self.writer = csv.DictWriter(self.file, fieldnames=self.FIELDS)
        if not append:
            self.writer.writeheader()
        self.echo = echo
        self.start = time.perf_counter()
        self.iteration, self.env_steps, self._first_steps = iteration, env_steps, env_steps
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
            rate = (self.env_steps - self._first_steps) / max(row["wall_s"], 1e-9)
            self.echo(f"iter {row['iteration']:4d}  steps {row['env_steps']:8d}  "
                      f"episodes {row['episodes']:4d}  "
                      f"return {row['mean_return']:8.2f}  duration {row['mean_duration_s']:6.3f} s  "
                      f"angle RMSE {row['angle_rmse_deg']:5.1f} deg  {rate:6.0f} steps/s")
        self.iteration += 1
        self._reset()
        return row

    def close(self) -> None:
        self.file.close()


def _train_ppo(envs: VecEnv, steps: int, seed: int, out: Path, log: IterationLog, checkpoint_every: int,
               config: PpoConfig, start: Path | None) -> Path:
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
    from stable_baselines3.common.vec_env import VecNormalize

    if start is not None and (scaling := vecnormalize_of(start)) is not None:
        envs = VecNormalize.load(str(scaling), envs)
    elif config.normalize_observations or config.normalize_rewards:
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
    agent = make_ppo(envs, config, seed) if start is None else PPO.load(start, env=envs)
    agent.learn(total_timesteps=steps - agent.num_timesteps, callback=[Logger(), checkpoints],
                reset_num_timesteps=False)
    path = out / "model.zip"
    agent.save(path)
    if isinstance(envs, VecNormalize):
        envs.save(str(out / "vecnormalize.pkl"))
    return path


def vecnormalize_of(model: Path) -> Path | None:
    """The observation and return scaling saved beside a PPO model or checkpoint, if it used one."""
    if model.parent.name == CHECKPOINTS:
        candidate = model.with_name(model.name.replace("model_", "model_vecnormalize_")).with_suffix(".pkl")
    else:
        candidate = model.parent / "vecnormalize.pkl"
    return candidate if candidate.is_file() else None


def _train_ppo_cma(envs: VecEnv, steps: int, seed: int, out: Path, log: IterationLog, checkpoint_every: int,
                   config: PpoCmaConfig, start: Path | None) -> Path:
    agent = PpoCma(envs.observation_space.shape[0], envs.action_space.low, envs.action_space.high, config, seed)
    if start is not None:
        agent.load(start)
    done = log.env_steps
    n_envs = envs.num_envs
    per_env = max(config.steps_per_iteration // n_envs, 1)
    state: dict[str, Any] = {"seed": seed + done}  # a resumed run's episodes are new ones
    next_checkpoint = done - done % checkpoint_every
    (out / CHECKPOINTS).mkdir(exist_ok=True)
    while done < steps:
        n = min(per_env, math.ceil((steps - done) / n_envs))
        batch = collect(envs, agent, n, state, on_step=log.step)
        agent.update(batch)
        log.end_iteration()
        done += n * n_envs
        if done >= next_checkpoint + checkpoint_every:
            next_checkpoint = done - done % checkpoint_every
            agent.save(out / CHECKPOINTS / f"model_{done}_steps.pt", done)
    path = out / "model.pt"
    agent.save(path, done)
    return path


def latest_model(run: Path) -> Path:
    """The newest model of a run: its final one if written, else its latest checkpoint."""
    for name in ("model.zip", "model.pt"):
        if (run / name).is_file():
            return run / name
    checkpoints = sorted((run / CHECKPOINTS).glob("model_*_steps.*"), key=_checkpoint_steps)
    checkpoints = [c for c in checkpoints if c.suffix in (".zip", ".pt")]
    if not checkpoints:
        raise FileNotFoundError(f"{run} holds no model and no checkpoint to resume from")
    return checkpoints[-1]


def _checkpoint_steps(path: Path) -> int:
    digits = path.stem.split("_")[-2]
    return int(digits) if digits.isdigit() else -1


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
    env_config = env_config or EnvConfig()
    (out / "env.yaml").write_text(yaml.safe_dump(env_config.model_dump()))
    run = {"algo": algo, "steps": steps, "seed": seed, "n_envs": n_envs}
    (out / "run.yaml").write_text(yaml.safe_dump(run))
    if algo == "ppo":
        config: PpoConfig | PpoCmaConfig = load_ppo_config()
        (out / "ppo.yaml").write_text(yaml.safe_dump(config.model_dump()))
    else:
        config = load_ppo_cma_config()
        (out / "ppo_cma.yaml").write_text(yaml.safe_dump(config.model_dump()))
    log = IterationLog(out / "progress.csv", echo)
    return _run(run, out, env_config, config, checkpoint_every, start=None, log=log)


def resume(out: str | Path, steps: int, checkpoint_every: int = 100_000,
           echo: Callable[[str], None] | None = print) -> Path:
    """Go on training the run in ``out`` from its newest model until ``steps`` environment steps in all.

    The run's own settings (``run.yaml``, ``env.yaml``, the agent's YAML) are used;
    ``run.yaml`` records the new total and where the run was resumed. PPO-CMA models
    written before their training state was saved resume with fresh optimisers and an
    empty history.
    """
    out = Path(out)
    if not (out / "run.yaml").is_file():
        raise FileNotFoundError(f"{out} is not a training run: no run.yaml (written by kneesim drl train)")
    run = yaml.safe_load((out / "run.yaml").read_text())
    start = latest_model(out)
    done = _steps_of(start, run)
    if steps <= done:
        raise ValueError(f"{out} has trained {done} steps already; ask for more than that, got {steps}")
    env_config = load_env_config_of(out)
    if run["algo"] == "ppo":
        config: PpoConfig | PpoCmaConfig = load_ppo_config(out / "ppo.yaml")
    else:
        config = load_ppo_cma_config(out / "ppo_cma.yaml")
    iterations = max(sum(1 for _ in (out / "progress.csv").open()) - 1, 0)
    run["resumed"] = [*run.get("resumed", []), {"from": str(start.relative_to(out)), "env_steps": done}]
    run["steps"] = steps
    (out / "run.yaml").write_text(yaml.safe_dump(run))
    if echo:
        echo(f"resuming {out} from {start.name} at {done} steps")
    log = IterationLog(out / "progress.csv", echo, iteration=iterations, env_steps=done)
    return _run(run, out, env_config, config, checkpoint_every, start=start, log=log)


# What a PPO-CMA model needs to act and to be evaluated; the rest of a saved agent (optimisers,
# the history of past iterations, random states) is for --resume only.
EXPORTED_STATE = ("policy", "critic", "scaler", "config", "env_steps")


def export_run(run: str | Path, out: str | Path) -> Path:
    """Copy a finished run's final model, without its training state, to ``out``; returns its path.

    ``out`` gets the run's YAML files (run, environment and algorithm settings), its
    ``progress.csv`` (the learning curve) and its final model. A PPO model (SB3's zip, whose
    optimiser state is small for these networks) and its observation scaling are copied as
    they are. A PPO-CMA model keeps :data:`EXPORTED_STATE` only: the history of past
    iterations that its variance update replays is about 20 MB after 3M steps, and only
    ``--resume`` needs it. ``kneesim drl eval OUT`` evaluates the copy as it evaluates the
    run, with the same actions; a run resumed from it starts with fresh optimisers and an
    empty history.

    Raises
    ------
    FileNotFoundError
        ``run`` is no finished training run (no ``run.yaml`` or no final model).
    """
    run, out = Path(run), Path(out)
    if not (run / "run.yaml").is_file():
        raise FileNotFoundError(f"{run} is not a training run: no run.yaml (written by kneesim drl train)")
    models = [run / name for name in ("model.zip", "model.pt") if (run / name).is_file()]
    if not models:
        raise FileNotFoundError(f"{run} holds no final model.zip or model.pt: the training did not finish")
    out.mkdir(parents=True, exist_ok=True)
    for source in [*sorted(run.glob("*.yaml")), run / "progress.csv", vecnormalize_of(models[0])]:
        if source is not None and source.is_file():
            (out / source.name).write_bytes(source.read_bytes())
    model = out / models[0].name
    if model.suffix == ".zip":
        model.write_bytes(models[0].read_bytes())
    else:
        state = torch.load(models[0], map_location="cpu", weights_only=False)
        torch.save({key: state[key] for key in EXPORTED_STATE if key in state}, model)
    return model


def load_env_config_of(run: Path) -> EnvConfig:
    """The environment settings a run was trained with (its ``env.yaml``)."""
    return validate_mapping(EnvConfig, yaml.safe_load((run / "env.yaml").read_text()), str(run / "env.yaml"))


def _steps_of(model: Path, run: dict[str, Any]) -> int:
    """Environment steps a model was trained for."""
    if model.parent.name == CHECKPOINTS:
        return _checkpoint_steps(model)
    if model.suffix == ".zip":
        from stable_baselines3 import PPO

        return int(PPO.load(model, device="cpu").num_timesteps)
    return int(torch.load(model, map_location="cpu", weights_only=False).get("env_steps") or run["steps"])


def _run(run: dict[str, Any], out: Path, env_config: EnvConfig, config: PpoConfig | PpoCmaConfig,
         checkpoint_every: int, start: Path | None, log: IterationLog) -> Path:
    algo, seed, n_envs = run["algo"], run["seed"], run["n_envs"]
    torch.manual_seed(seed)
    envs = make_vec_envs(env_config, n_envs, seed + log.env_steps, rescale_actions=algo == "ppo")
    try:
        runner = _train_ppo if algo == "ppo" else _train_ppo_cma
        return runner(envs, run["steps"], seed, out, log, checkpoint_every, config, start)
    finally:
        log.close()
        envs.close()
