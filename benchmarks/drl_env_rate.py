"""Throughput of the deep-RL walking environment and of the two agents' training, on one core.

Prints environment steps per second (0.005 s control steps, random actions, resets
included; issue 6's goal is >= 2,000) and, for PPO+IL and PPO-CMA+IL, the wall time
per 1,000 environment steps of training (rollout plus update), from which the time
of a full comparison run follows.

    nice -n 15 python benchmarks/drl_env_rate.py [--train-steps 8192]
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np
import torch
from drl_agents.env import TransfemoralWalkEnv
from drl_agents.train import train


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


def training_seconds_per_1000(agent: str, steps: int) -> float:
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        train(agent, steps, seed=0, out=out, echo=None)
        return 1000.0 * (time.perf_counter() - start) / steps


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--train-steps", type=int, default=8192)
    args = parser.parse_args()
    torch.set_num_threads(1)
    for substeps in (5, 2):
        rate = env_rate(substeps=substeps)
        print(f"environment, {substeps} physics steps per control step: {rate:7.0f} steps/s (goal >= 2000)")
    for agent in ("ppo", "ppo-cma"):
        per_1000 = training_seconds_per_1000(agent, args.train_steps)
        print(f"training {agent:7s}: {per_1000:5.2f} s per 1000 env steps "
              f"({1000 / per_1000:5.0f} steps/s; 1e6 steps = {per_1000 * 1000 / 3600:4.1f} h)")
