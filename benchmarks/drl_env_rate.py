"""Throughput of the deep-RL walking environment and of the two agents' training.

Prints environment steps per second on one core (0.005 s control steps, random
actions, resets included; issue 6's goal is >= 2,000); the same through SB3's
``SubprocVecEnv`` with ``--envs`` environments, as a ratio to one environment in the
same run; and, for PPO+IL and PPO-CMA+IL, the wall time per 1,000 environment steps of
training (rollout plus update) with one and with ``--envs`` environments, from which
the time of a long run follows.

    python benchmarks/drl_env_rate.py [--train-steps 8192] [--envs 2]
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np
import torch
from drl_agents.env import EnvConfig, TransfemoralWalkEnv
from drl_agents.train import make_vec_envs, train


def env_rate(steps: int = 4000, substeps: int | None = None) -> float:
    env = TransfemoralWalkEnv(**({"physics_substeps": substeps} if substeps else {}))
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    low, high = env.action_space.low, env.action_space.high
    actions = rng.uniform(low, high, (steps, low.size)).astype(np.float32)
    start = time.perf_counter()
    for action in actions:
        *_, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    elapsed = time.perf_counter() - start
    env.close()
    return steps / elapsed


def vec_env_rate(n_envs: int, steps: int = 8000) -> float:
    """Steps per second of all ``n_envs`` environments together (subprocesses when more than one)."""
    envs = make_vec_envs(EnvConfig(), n_envs, seed=0)
    envs.reset()
    rng = np.random.default_rng(0)
    low, high = envs.action_space.low, envs.action_space.high
    actions = rng.uniform(low, high, (steps // n_envs, n_envs, low.size)).astype(np.float32)
    start = time.perf_counter()
    for action in actions:
        envs.step(action)  # SB3 resets finished episodes itself
    elapsed = time.perf_counter() - start
    envs.close()
    return actions.shape[0] * n_envs / elapsed


def training_seconds_per_1000(agent: str, steps: int, n_envs: int = 1) -> float:
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        train(agent, steps, seed=0, out=out, n_envs=n_envs, echo=None)
        return 1000.0 * (time.perf_counter() - start) / steps


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--train-steps", type=int, default=8192)
    parser.add_argument("--envs", type=int, default=2, help="environments side by side (one per core)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    for substeps in (5, 2):
        rate = env_rate(substeps=substeps)
        print(f"environment, {substeps} physics steps per control step: {rate:7.0f} steps/s (goal >= 2000)")
    one, many = vec_env_rate(1), vec_env_rate(args.envs)
    print(f"SubprocVecEnv: 1 env {one:.0f} steps/s, {args.envs} envs {many:.0f}, ratio {many / one:4.2f}")
    for agent in ("ppo", "ppo-cma"):
        for n_envs in (1, args.envs):
            per_1000 = training_seconds_per_1000(agent, args.train_steps, n_envs)
            print(f"training {agent:7s}, {n_envs} env(s): {per_1000:5.2f} s per 1000 env steps "
                  f"({1000 / per_1000:5.0f} steps/s; 1e6 steps = {per_1000 * 1000 / 3600:4.1f} h)")
