"""PPO-CMA (Hamalainen, Babadi, Ma, Lehtinen 2020, arXiv 1810.02541) in PyTorch, "PPO-CMA-m" variant.

Read top to bottom, like CleanRL. Each iteration (paper Algorithm 1, reference code
``ppocma/ppocma`` ``Agent.update`` and ``Policy.train``):

1. Run the policy for :attr:`PpoCmaConfig.steps_per_iteration` steps (Rollout).
2. Update the running state scaler with the new states.
3. Train the critic (2 x 128 leaky ReLU, state + time-step feature, L1 loss) on the
   discounted returns of the new data.
4. Estimate advantages with GAE (gamma 0.99, lambda 0.95) using the trained critic,
   and scale them by their standard deviation (no centring).
5. Push (states, actions, advantages) into the history of the last H = 12 iterations.
6. Rank-mu update of the covariance ("variance first"): train the variance network
   on minibatches drawn from the whole history, weighting each sample by its
   *positive* advantage only, with the mean network frozen (its output detached).
   This fits the exploration Gaussian to the actions that did better than average
   around the current mean, so the variance grows along directions of progress
   (the CMA-ES evolution-path heuristic approximated by the history).
7. Then train the mean network on the current iteration only, variance frozen:
   positive-advantage actions attract the mean; each negative-advantage action a is
   mirrored through the old mean, a' = 2 mu_old(s) - a, and used as a positive sample
   with weight -A * k, where k = mean_j exp(-0.5 (a_j - mu_old_j)^2 / (sigma_k^2 c_j))
   is a Gaussian kernel (sigma_k = 1) that trusts the mirror (a locally linear
   advantage) only near the mean.

Both policy losses are advantage-weighted Gaussian negative log-likelihoods (the
thesis's Eq. 3 with the Gaussian's 1/2 on the squared term):
L = -mean_i w_i sum_j [-(a_ij - mu_ij)^2 / (2 c_ij) - 0.5 log c_ij].
Networks: mean and variance 2 x 128 leaky ReLU each, outputs soft-clipped with a
sigmoid to the action range (mean) and to [log sigma_min^2, log (high - low)^2]
(log variance); Adam, learning rate 5e-4 for all three networks.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from kneesim_core.config import StrictModel
from pydantic import Field
from stable_baselines3.common.vec_env import VecEnv
from torch import nn


class PpoCmaConfig(StrictModel):
    """Hyper-parameters (the thesis's Table III where it gives them)."""

    steps_per_iteration: int = Field(default=4096, ge=16)
    minibatch_size: int = Field(default=512, ge=1)
    minibatches_per_update: int = Field(default=100, ge=1, description="per network per iteration")
    history: int = Field(default=12, ge=1, description="iterations kept for the variance update (H)")
    learning_rate: float = Field(default=5e-4, gt=0.0, lt=1.0)
    gamma: float = Field(default=0.99, gt=0.0, le=1.0)
    gae_lambda: float = Field(default=0.95, ge=0.0, le=1.0)
    hidden: int = Field(default=128, ge=1)
    min_sigma: float = Field(default=0.01, gt=0.0)
    init_sigma_fraction: float = Field(default=0.5, gt=0.0, le=1.0, description="initial sd / (high - low)")
    mirror_kernel_sigma: float = Field(default=1.0, gt=0.0)
    critic_time_scale: float = Field(default=0.001, ge=0.0, description="time-step feature per step")


def mlp(n_in: int, n_out: int, hidden: int) -> nn.Sequential:
    """2 hidden layers of ``hidden`` leaky-ReLU units."""
    return nn.Sequential(nn.Linear(n_in, hidden), nn.LeakyReLU(), nn.Linear(hidden, hidden), nn.LeakyReLU(),
                         nn.Linear(hidden, n_out))


def soft_clip(x: torch.Tensor, low: torch.Tensor, high: torch.Tensor) -> torch.Tensor:
    return low + (high - low) * torch.sigmoid(x)


class GaussianPolicy(nn.Module):
    """Separate mean and log-variance networks of a diagonal Gaussian over actions."""

    def __init__(self, obs_dim: int, low: np.ndarray, high: np.ndarray, config: PpoCmaConfig) -> None:
        super().__init__()
        self.register_buffer("low", torch.as_tensor(low, dtype=torch.float32))
        self.register_buffer("high", torch.as_tensor(high, dtype=torch.float32))
        span = self.high - self.low
        self.register_buffer("min_log_var", torch.full_like(span, 2 * math.log(config.min_sigma)))
        self.register_buffer("max_log_var", 2 * torch.log(span))
        self.mean_net = mlp(obs_dim, low.size, config.hidden)
        self.log_var_net = mlp(obs_dim, low.size, config.hidden)
        # Start at the action range's centre with sd = init_sigma_fraction * range for every
        # state (the reference code pretrains to this; zero output weights do it exactly).
        target = 2 * torch.log(config.init_sigma_fraction * span)
        fraction = (target - self.min_log_var) / (self.max_log_var - self.min_log_var)
        with torch.no_grad():
            for net, bias in ((self.mean_net, torch.zeros_like(span)),
                              (self.log_var_net, torch.logit(fraction))):
                net[-1].weight.zero_()
                net[-1].bias.copy_(bias)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and log variance, each (batch, action_dim)."""
        mean = soft_clip(self.mean_net(obs), self.low, self.high)
        log_var = soft_clip(self.log_var_net(obs), self.min_log_var, self.max_log_var)
        return mean, log_var


def gaussian_log_prob(actions: torch.Tensor, mean: torch.Tensor, log_var: torch.Tensor) -> torch.Tensor:
    """log N(a; mu, diag(exp(log_var))) up to its constant, per sample (batch,)."""
    return (-0.5 * (actions - mean) ** 2 / log_var.exp() - 0.5 * log_var).sum(dim=1)


def variance_loss(policy: GaussianPolicy, obs: torch.Tensor, actions: torch.Tensor,
                  advantages: torch.Tensor) -> torch.Tensor:
    """Step 6: positive advantages only, the mean frozen (detached)."""
    mean, log_var = policy(obs)
    weights = advantages.clamp(min=0.0)
    return -(weights * gaussian_log_prob(actions, mean.detach(), log_var)).mean()


def mirror(actions: torch.Tensor, old_mean: torch.Tensor) -> torch.Tensor:
    """Reflect actions through the old mean: a' = 2 mu_old - a."""
    return 2.0 * old_mean - actions


def mean_loss(policy: GaussianPolicy, obs: torch.Tensor, actions: torch.Tensor, old_mean: torch.Tensor,
              advantages: torch.Tensor, kernel_sigma: float) -> torch.Tensor:
    """Step 7: positive samples plus mirrored negative ones, the variance frozen (detached)."""
    mean, log_var = policy(obs)
    log_var = log_var.detach()
    positive = advantages.clamp(min=0.0)
    negative = (-advantages).clamp(min=0.0)
    kernel = torch.exp(-0.5 * (actions - old_mean) ** 2 / (kernel_sigma**2 * log_var.exp())).mean(dim=1)
    loss = -(positive * gaussian_log_prob(actions, mean, log_var)).mean()
    return loss - (negative * kernel * gaussian_log_prob(mirror(actions, old_mean), mean, log_var)).mean()


class RunningScaler:
    """Running mean and sd of observations (all data seen so far), as in the reference code."""

    def __init__(self, dim: int) -> None:
        self.n, self.mean, self.m2 = 0, np.zeros(dim), np.zeros(dim)

    def update(self, x: np.ndarray) -> None:
        n = x.shape[0]
        mean, var = x.mean(axis=0), x.var(axis=0)
        total = self.n + n
        delta = mean - self.mean
        self.m2 += var * n + delta**2 * self.n * n / total
        self.mean += delta * n / total
        self.n = total

    def __call__(self, x: np.ndarray) -> np.ndarray:
        sd = np.sqrt(self.m2 / max(self.n, 1))
        # A constant input (sd 0) is only centred, not blown up.
        return (x - self.mean) / np.where(sd > 1e-6, sd, 1.0)


@dataclass
class Rollout:
    """One iteration of experience (T steps, in time order across episodes)."""

    obs: np.ndarray  # (T, obs_dim) raw observations
    actions: np.ndarray  # (T, action_dim), as executed (clipped)
    rewards: np.ndarray  # (T,)
    terminated: np.ndarray  # (T,) the episode ended in a terminal state after this step
    truncated: np.ndarray  # (T,) the episode was cut (time limit or the end of the rollout)
    next_obs: np.ndarray  # (T, obs_dim) observation after each step
    time_steps: np.ndarray  # (T,) step index within its episode
    episode_returns: list[float]
    episode_lengths: list[int]


class PpoCma:
    """The agent: policy (mean and variance networks), critic, scaler and history.

    Parameters
    ----------
    obs_dim : int
    low, high : numpy.ndarray, shape (action_dim,)
        Action bounds.
    config : PpoCmaConfig
    seed : int
        Seeds torch and the minibatch sampler.
    device : str, optional
        ``"cuda"`` when a GPU is present, else ``"cpu"``, unless given.
    """

    def __init__(self, obs_dim: int, low: np.ndarray, high: np.ndarray, config: PpoCmaConfig | None = None,
                 seed: int = 0, device: str | None = None) -> None:
        self.config = config or PpoCmaConfig()
        torch.manual_seed(seed)
        self.rng = np.random.default_rng(seed)
        self.device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
        self.low, self.high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
        self.policy = GaussianPolicy(obs_dim, self.low, self.high, self.config).to(self.device)
        self.critic = mlp(obs_dim + 1, 1, self.config.hidden).to(self.device)
        lr = self.config.learning_rate
        self.mean_optimizer = torch.optim.Adam(self.policy.mean_net.parameters(), lr=lr)
        self.variance_optimizer = torch.optim.Adam(self.policy.log_var_net.parameters(), lr=lr)
        self.critic_optimizer = torch.optim.Adam(self.critic.parameters(), lr=lr)
        self.scaler = RunningScaler(obs_dim)
        self.history: deque[tuple[np.ndarray, np.ndarray, np.ndarray]] = deque(maxlen=self.config.history)

    def _tensor(self, x: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(x, dtype=torch.float32, device=self.device)

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """Actions (N, action_dim) for observations (N, obs_dim), clipped to the bounds."""
        mean, log_var = self.policy(self._tensor(self.scaler(obs)))
        action = mean if deterministic else mean + (0.5 * log_var).exp() * torch.randn_like(mean)
        return np.clip(action.cpu().numpy().astype(np.float64), self.low, self.high)

    def mean_sigma(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Policy mean and sd for a batch of raw observations (N, obs_dim)."""
        with torch.no_grad():
            mean, log_var = self.policy(self._tensor(self.scaler(obs)))
        return mean.cpu().numpy(), (0.5 * log_var).exp().cpu().numpy()

    def _critic_input(self, obs: np.ndarray, time_steps: np.ndarray) -> torch.Tensor:
        feature = (time_steps * self.config.critic_time_scale)[:, None]
        return self._tensor(np.concatenate([self.scaler(obs), feature], axis=1))

    def _values(self, obs: np.ndarray, time_steps: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return self.critic(self._critic_input(obs, time_steps))[:, 0].cpu().numpy().astype(np.float64)

    def _minibatches(self, n: int):
        size = min(self.config.minibatch_size, n)
        for _ in range(self.config.minibatches_per_update):
            yield self.rng.integers(0, n, size)

    def update(self, batch: Rollout) -> dict[str, float]:
        """Steps 2-7 of the module docstring on one iteration's data; returns training statistics."""
        cfg = self.config
        # 2. Scaler.
        self.scaler.update(batch.obs)
        # 3. Critic on discounted returns; a cut episode is bootstrapped with the critic's value.
        next_values = self._values(batch.next_obs, batch.time_steps + 1)
        returns = np.zeros_like(batch.rewards)
        running = 0.0
        for t in reversed(range(len(returns))):
            if batch.terminated[t]:
                running = 0.0
            elif batch.truncated[t]:
                running = next_values[t]
            running = batch.rewards[t] + cfg.gamma * running
            returns[t] = running
        critic_in, target = self._critic_input(batch.obs, batch.time_steps), self._tensor(returns)
        for idx in self._minibatches(len(returns)):
            critic_loss = (self.critic(critic_in[idx])[:, 0] - target[idx]).abs().mean()
            self.critic_optimizer.zero_grad()
            critic_loss.backward()
            self.critic_optimizer.step()
        # 4. GAE with the trained critic.
        values = self._values(batch.obs, batch.time_steps)
        next_values = np.where(batch.terminated, 0.0, self._values(batch.next_obs, batch.time_steps + 1))
        advantages = np.zeros_like(batch.rewards)
        running = 0.0
        for t in reversed(range(len(advantages))):
            if batch.terminated[t] or batch.truncated[t]:
                running = 0.0
            delta = batch.rewards[t] + cfg.gamma * next_values[t] - values[t]
            running = delta + cfg.gamma * cfg.gae_lambda * running
            advantages[t] = running
        advantages = advantages / (advantages.std() + 1e-10)
        # 5. History.
        self.history.append((batch.obs, batch.actions, advantages))
        # 6. Variance network on the history, positive advantages, mean frozen.
        obs_h = np.concatenate([h[0] for h in self.history])
        act_h = self._tensor(np.concatenate([h[1] for h in self.history]))
        adv_h = self._tensor(np.concatenate([h[2] for h in self.history]))
        obs_h = self._tensor(self.scaler(obs_h))  # re-scaled with the current scaler
        for idx in self._minibatches(len(adv_h)):
            loss = variance_loss(self.policy, obs_h[idx], act_h[idx], adv_h[idx])
            self.variance_optimizer.zero_grad()
            loss.backward()
            self.variance_optimizer.step()
        # 7. Mean network on this iteration, mirrored negatives, variance frozen.
        obs_c = self._tensor(self.scaler(batch.obs))
        act_c, adv_c = self._tensor(batch.actions), self._tensor(advantages)
        with torch.no_grad():
            old_mean = self.policy(obs_c)[0]
        for idx in self._minibatches(len(adv_c)):
            loss = mean_loss(self.policy, obs_c[idx], act_c[idx], old_mean[idx], adv_c[idx],
                             cfg.mirror_kernel_sigma)
            self.mean_optimizer.zero_grad()
            loss.backward()
            self.mean_optimizer.step()
        sigma = self.mean_sigma(batch.obs[: min(256, len(batch.obs))])[1]
        return {"mean_sigma": float(sigma.mean()), "critic_l1": float(critic_loss.detach())}

    def save(self, path: str | Path, env_steps: int | None = None) -> None:
        """Write everything training needs to go on: networks, scaler, optimisers, history,
        random states and the environment steps trained so far."""
        torch.save({"policy": self.policy.state_dict(), "critic": self.critic.state_dict(),
                    "scaler": (self.scaler.n, self.scaler.mean, self.scaler.m2),
                    "config": self.config.model_dump(), "env_steps": env_steps,
                    "optimizers": [o.state_dict() for o in self._optimizers()],
                    "history": list(self.history), "rng": self.rng.bit_generator.state,
                    "torch_rng": torch.get_rng_state()}, path)

    def load(self, path: str | Path) -> int | None:
        """Load a saved agent; returns its environment steps (None if not recorded).

        A file without the training state (networks and scaler only) loads too: its
        optimisers start afresh and its history empty.
        """
        state = torch.load(path, map_location=self.device, weights_only=False)
        self.policy.load_state_dict(state["policy"])
        self.critic.load_state_dict(state["critic"])
        self.scaler.n, self.scaler.mean, self.scaler.m2 = state["scaler"]
        if "optimizers" in state:
            for optimizer, saved in zip(self._optimizers(), state["optimizers"], strict=True):
                optimizer.load_state_dict(saved)
            self.history.extend(state["history"])
            self.rng.bit_generator.state = state["rng"]
            torch.set_rng_state(state["torch_rng"])
        return state.get("env_steps")

    def _optimizers(self) -> tuple[torch.optim.Adam, ...]:
        return self.mean_optimizer, self.variance_optimizer, self.critic_optimizer


def collect(envs: VecEnv, agent: PpoCma, steps_per_env: int, state: dict,
            on_step: Callable[[bool, dict], None] | None = None) -> Rollout:
    """Run ``agent`` in the n environments of ``envs`` for ``steps_per_env`` steps each.

    The rollout holds the n trajectories one after another (env-major), each ending in a
    cut unless its last step ended an episode, so that returns and GAE run over it as over
    one environment's. ``state`` carries the open episodes across calls; ``state["seed"]``
    seeds the first reset (environment i gets seed + i, SB3's convention).
    ``on_step(episode_done, info)`` is called after every step of every environment
    (for logging).
    """
    n = envs.num_envs
    if "obs" not in state:
        envs.seed(state.get("seed"))
        state["obs"] = envs.reset()
        state["t"], state["return"] = np.zeros(n, dtype=np.int64), np.zeros(n)
    shape = (steps_per_env, n)
    obs_a, next_a = np.zeros(shape + state["obs"].shape[1:]), np.zeros(shape + state["obs"].shape[1:])
    act_a = np.zeros(shape + agent.low.shape)
    rew_a, time_a = np.zeros(shape), np.zeros(shape)
    term_a, trunc_a = np.zeros(shape, dtype=bool), np.zeros(shape, dtype=bool)
    returns, lengths = [], []
    for k in range(steps_per_env):
        obs = state["obs"]
        actions = agent.act(obs)
        next_obs, rewards, dones, infos = envs.step(actions.astype(np.float32))
        for i, (reward, done, info) in enumerate(zip(rewards, dones, infos, strict=True)):
            if on_step is not None:
                on_step(bool(done), info)
            truncated = bool(done) and info.get("TimeLimit.truncated", False)
            term_a[k, i] = bool(done) and not truncated
            trunc_a[k, i] = truncated
            # On done SB3 has already reset: the step's real successor is in the info.
            next_a[k, i] = info["terminal_observation"] if done else next_obs[i]
            state["return"][i] += float(reward)
            time_a[k, i] = state["t"][i]
            state["t"][i] += 1
            if done:
                returns.append(float(state["return"][i]))
                lengths.append(int(state["t"][i]))
                state["t"][i], state["return"][i] = 0, 0.0
        obs_a[k], act_a[k], rew_a[k] = obs, actions, rewards
        state["obs"] = next_obs
    trunc_a[-1] |= ~term_a[-1]  # the rollout's end cuts every open episode

    def env_major(x: np.ndarray) -> np.ndarray:
        return np.swapaxes(x, 0, 1).reshape((-1,) + x.shape[2:])

    return Rollout(env_major(obs_a), env_major(act_a), env_major(rew_a), env_major(term_a),
                   env_major(trunc_a), env_major(next_a), env_major(time_a), returns, lengths)
