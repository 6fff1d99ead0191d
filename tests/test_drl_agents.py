"""PPO-CMA's update rules and short learning runs of both agents (issue 6)."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

torch = pytest.importorskip("torch", reason="needs the drl extra: pip install -e '.[drl]'")
gym = pytest.importorskip("gymnasium", reason="needs the drl extra: pip install -e '.[drl]'")

from drl_agents.ppo_cma import (  # noqa: E402
    GaussianPolicy,
    PpoCma,
    PpoCmaConfig,
    collect,
    gaussian_log_prob,
    mean_loss,
    mirror,
    variance_loss,
)
from drl_agents.train import load_ppo_cma_config, load_ppo_config, make_ppo  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

torch.set_num_threads(1)


class QuadraticBandit(gym.Env):
    """One-step episodes; reward -|a - target|^2 for a 2-D action in [-bound, bound]^2.

    The observation is a constant 1 (a zero input would leave SB3's state-dependent
    exploration without features).
    """

    def __init__(self, target=(0.7, -0.2), bound: float = 1.0) -> None:
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.action_space = gym.spaces.Box(-bound, bound, (2,), np.float32)
        self.target = np.array(target)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.ones(1, np.float32), {}

    def step(self, action):
        reward = -float(np.sum((np.asarray(action, dtype=float) - self.target) ** 2))
        return np.ones(1, np.float32), reward, True, False, {}


def _policy(seed: int = 0) -> GaussianPolicy:
    torch.manual_seed(seed)
    policy = GaussianPolicy(3, -np.ones(2), np.ones(2), PpoCmaConfig())
    # Random output layers, so that mean and variance depend on the state.
    for net in (policy.mean_net, policy.log_var_net):
        torch.nn.init.normal_(net[-1].weight, std=0.3)
    return policy


def _batch():
    torch.manual_seed(1)
    obs = torch.randn(6, 3)
    actions = torch.rand(6, 2) * 2 - 1
    advantages = torch.tensor([1.0, -1.0, 2.0, -0.5, 0.0, 0.3])
    return obs, actions, advantages


def test_variance_step_uses_positive_advantages_with_the_mean_frozen() -> None:
    policy = _policy()
    obs, actions, advantages = _batch()
    loss = variance_loss(policy, obs, actions, advantages)
    mean, log_var = policy(obs)
    positive = advantages > 0
    expected = -(advantages[positive] * gaussian_log_prob(actions[positive], mean[positive],
                                                         log_var[positive])).sum() / len(advantages)
    assert loss.item() == pytest.approx(expected.item(), rel=1e-6)
    # Moving the negative-advantage actions anywhere changes nothing.
    moved = actions.clone()
    moved[~positive] = -moved[~positive] * 0.3 + 0.5
    assert variance_loss(policy, obs, moved, advantages).item() == pytest.approx(loss.item(), rel=1e-6)
    loss.backward()
    assert all(p.grad is None or torch.all(p.grad == 0) for p in policy.mean_net.parameters())
    assert any(torch.any(p.grad != 0) for p in policy.log_var_net.parameters())


def test_mean_step_mirrors_negative_advantages_with_the_variance_frozen() -> None:
    policy = _policy()
    obs, actions, advantages = _batch()
    with torch.no_grad():
        old_mean, log_var = policy(obs)
    a = torch.tensor([[0.3, -0.1]])
    mu = torch.tensor([[0.1, 0.2]])
    assert torch.allclose(mirror(a, mu), torch.tensor([[-0.1, 0.5]]))
    loss = mean_loss(policy, obs, actions, old_mean, advantages, kernel_sigma=1.0)
    mean, _ = policy(obs)
    kernel = torch.exp(-0.5 * (actions - old_mean) ** 2 / log_var.exp()).mean(dim=1)
    expected = 0.0
    for i, adv in enumerate(advantages):
        if adv > 0:
            expected -= adv * gaussian_log_prob(actions[i:i + 1], mean[i:i + 1], log_var[i:i + 1])
        elif adv < 0:
            reflected = 2 * old_mean[i:i + 1] - actions[i:i + 1]
            expected -= -adv * kernel[i] * gaussian_log_prob(reflected, mean[i:i + 1], log_var[i:i + 1])
    assert loss.item() == pytest.approx(expected.item() / len(advantages), rel=1e-5)
    loss.backward()
    assert all(p.grad is None or torch.all(p.grad == 0) for p in policy.log_var_net.parameters())


def test_a_negative_sample_pushes_the_mean_away() -> None:
    """One action right of the mean with a negative advantage: the mean moves left (to its mirror)."""
    policy = _policy()
    obs = torch.zeros(1, 3)
    optimizer = torch.optim.Adam(policy.mean_net.parameters(), lr=1e-2)
    with torch.no_grad():
        old_mean = policy(obs)[0]
    action = old_mean + torch.tensor([[0.2, 0.0]])
    for _ in range(20):
        loss = mean_loss(policy, obs, action, old_mean, torch.tensor([-1.0]), kernel_sigma=1.0)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        shift = (policy(obs)[0] - old_mean)[0]
    assert shift[0] < -0.1 and abs(shift[1]) < 0.3 * abs(shift[0]), shift


def test_history_holds_the_last_h_iterations() -> None:
    env = DummyVecEnv([QuadraticBandit])
    config = PpoCmaConfig(steps_per_iteration=32, minibatch_size=32, minibatches_per_update=2, history=3)
    agent = PpoCma(1, env.action_space.low, env.action_space.high, config, seed=0, device="cpu")
    state = {"seed": 0}
    batches = []
    for _ in range(5):
        batches.append(collect(env, agent, 32, state))
        agent.update(batches[-1])
    assert len(agent.history) == 3
    np.testing.assert_array_equal(agent.history[0][1], batches[2].actions)


def test_ppo_cma_grows_variance_along_progress_and_converges() -> None:
    """The CMA behaviour on a quadratic bandit: starting narrow and far from the optimum, the sd
    grows along the direction of progress (x) but not across it (y), then shrinks at the optimum."""
    bandit = QuadraticBandit(target=(0.7, -0.2))
    env = DummyVecEnv([lambda: bandit])
    config = PpoCmaConfig(steps_per_iteration=64, minibatch_size=64, minibatches_per_update=20,
                          init_sigma_fraction=0.05)
    agent = PpoCma(1, env.action_space.low, env.action_space.high, config, seed=0, device="cpu")
    state = {"seed": 0}
    sigmas, rewards = [], []
    for _ in range(30):
        batch = collect(env, agent, 64, state)
        rewards.append(batch.rewards.mean())
        agent.update(batch)
        sigmas.append(agent.mean_sigma(np.ones((1, 1)))[1][0])
    sigmas = np.array(sigmas)
    initial = 0.05 * 2.0
    assert sigmas[:, 0].max() > 2.5 * initial  # grew along x
    assert sigmas[:, 1].max() < 1.5 * initial  # not along y
    mean = agent.mean_sigma(np.ones((1, 1)))[0][0]
    np.testing.assert_allclose(mean, bandit.target, atol=0.05)
    assert sigmas[-1, 0] < 0.3 * sigmas[:, 0].max()
    assert np.mean(rewards[-5:]) > 0.1 * rewards[0]  # -0.56 -> better than -0.056


def test_sb3_ppo_with_table_ii_settings_improves_on_a_bandit() -> None:
    """Table II's PPO (smaller rollouts) moves its mean action onto the optimum of a bandit.

    The action box is wide (+-4) against SB3's initial sd of 1: in a +-1 box most samples
    are clipped, and the clipped ones' advantages drag the mean past the optimum."""
    from stable_baselines3.common.monitor import Monitor

    config = load_ppo_config().model_copy(update={"n_steps": 256, "batch_size": 64})
    env = Monitor(QuadraticBandit(target=(1.6, -1.2), bound=4.0))
    agent = make_ppo(env, config, seed=0, device="cpu")
    assert agent.policy.mlp_extractor.policy_net[0].out_features == 312
    assert agent.gamma == 0.999 and agent.n_epochs == 4 and agent.ent_coef == 0.01

    def mean_action_reward() -> float:
        action = agent.predict(np.ones((1, 1), np.float32), deterministic=True)[0][0]
        return -float(np.sum((action - env.unwrapped.target) ** 2))

    before = mean_action_reward()
    agent.learn(total_timesteps=4096)
    after = mean_action_reward()
    assert before < -3.5 and after > -0.3, (before, after)
    rewards = env.get_episode_rewards()
    assert np.mean(rewards[-256:]) > 0.5 * np.mean(rewards[:256])


def test_train_command_writes_learning_curve_checkpoints_and_model(tmp_path) -> None:
    """Two environments in subprocesses; one PPO-CMA iteration of 300 steps each."""
    from kneesim.cli import main

    out = tmp_path / "run"
    assert main(["drl", "train", "--algo", "ppo-cma", "--steps", "600", "--seed", "3", "--envs", "2",
                 "--checkpoint-every", "500", "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "progress.csv").open()))
    assert len(rows) == 1 and int(rows[0]["env_steps"]) == 600
    assert int(rows[0]["episodes"]) >= 2 and float(rows[0]["mean_duration_s"]) > 0.0
    assert 0.0 < float(rows[0]["angle_rmse_deg"]) < 90.0
    assert float(rows[0]["actuator_sum_nm"]) > 0.0
    assert (out / "model.pt").stat().st_size > 10_000
    assert [p.name for p in (out / "checkpoints").iterdir()] == ["model_600_steps.pt"]
    assert yaml.safe_load((out / "run.yaml").read_text()) == {"algo": "ppo-cma", "steps": 600, "seed": 3,
                                                              "n_envs": 2}
    assert main(["drl", "train", "--algo", "ppo", "--steps", "0", "--out", str(out)]) == 2
    assert main(["drl", "train", "--algo", "ppo", "--steps", "10", "--envs", "0", "--out", str(out)]) == 2


class CountdownEnv(gym.Env):
    """Episodes of ``length`` steps whose observation is the step index; reward = that index."""

    def __init__(self, length: int) -> None:
        self.length = length
        self.observation_space = gym.spaces.Box(0.0, 100.0, (1,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.k = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.k += 1
        return np.full(1, self.k, np.float32), float(self.k), self.k == self.length, False, {}


def test_vectorised_rollout_is_env_major_and_keeps_terminal_observations() -> None:
    """Two environments with episodes of 3 and 4 steps, 5 steps each: each environment's
    trajectory in one piece, the real last observation of an episode (not SB3's reset one),
    the step index restarting after each end and the rollout's end cutting open episodes."""
    envs = DummyVecEnv([lambda: CountdownEnv(3), lambda: CountdownEnv(4)])
    agent = PpoCma(1, -np.ones(1), np.ones(1), PpoCmaConfig(), seed=0, device="cpu")
    batch = collect(envs, agent, 5, {"seed": 0})
    np.testing.assert_array_equal(batch.obs[:, 0], [0, 1, 2, 0, 1, 0, 1, 2, 3, 0])
    np.testing.assert_array_equal(batch.next_obs[:, 0], [1, 2, 3, 1, 2, 1, 2, 3, 4, 1])
    np.testing.assert_array_equal(batch.rewards, batch.next_obs[:, 0])
    np.testing.assert_array_equal(batch.time_steps, batch.obs[:, 0])
    np.testing.assert_array_equal(batch.terminated, [0, 0, 1, 0, 0, 0, 0, 0, 1, 0])
    np.testing.assert_array_equal(batch.truncated, [0, 0, 0, 0, 1, 0, 0, 0, 0, 1])
    assert sorted(batch.episode_lengths) == [3, 4] and sorted(batch.episode_returns) == [6.0, 10.0]


SHORT_TRAINING_STEPS = 100_000


@pytest.fixture(scope="module")
def short_trainings(tmp_path_factory) -> dict[str, Path]:
    """Both agents' 100k-step runs, trained side by side by ``kneesim drl train`` (one torch
    thread each): on CI's two cores that halves the suite's longest wait."""
    out = tmp_path_factory.mktemp("short_training")
    runs = {algo: out / algo for algo in ("ppo", "ppo-cma")}
    procs = {algo: subprocess.Popen(
        [sys.executable, "-m", "kneesim.cli", "drl", "train", "--algo", algo, "--steps",
         str(SHORT_TRAINING_STEPS), "--seed", "0", "--out", str(run), "--threads", "1"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True) for algo, run in runs.items()}
    for algo, proc in procs.items():
        _, err = proc.communicate(timeout=3600)
        assert proc.returncode == 0, f"{algo}: {err[-2000:]}"
    return runs


@pytest.mark.parametrize("algo", ["ppo", "ppo-cma"])
def test_short_training_outlasts_a_random_policy(algo, short_trainings) -> None:
    """Issue test 3: 100k steps (8 simulated minutes; about 2 min of CI each, both at once) of
    training keep the model up 15 % longer than a random policy, over the same 20 start states.

    Measured (mean-action episodes, training seeds 0 and 1): PPO+IL 0.96 and 1.00 s, PPO-CMA+IL
    1.05 and 1.18 s, against 0.76 s for the random policy: ratios 1.27-1.56. On 2026-12-17,
    20k-step checkpoints of seed 0 gave PPO+IL 1.00, 1.03, 1.08, 1.24, 1.25 and PPO-CMA+IL
    1.01, 1.15, 1.22, 1.17, 1.27: fewer steps would not clear the margin.
    """
    from drl_agents.evaluate import evaluate, random_policy, run_episodes

    trained = evaluate(short_trainings[algo], episodes=20, seed=500).durations_s.mean()
    random = np.mean([e.duration_s for e in run_episodes(random_policy(0), 20, seed=500)])
    assert trained > 1.15 * random, (trained, random)


@pytest.mark.parametrize("algo", ["ppo-cma", "ppo"])
def test_a_resumed_run_goes_on_where_it_stopped(algo, tmp_path) -> None:
    """Resuming from the newest model carries on the step count, the learning curve and the
    agent's training state (PPO-CMA: its history and its optimisers' step counts)."""
    from drl_agents.train import resume, train

    short = 4096 if algo == "ppo-cma" else 2048  # one iteration
    train(algo, short, 1, tmp_path, echo=None)
    resume(tmp_path, 2 * short, echo=None)
    rows = list(csv.DictReader((tmp_path / "progress.csv").open()))
    assert [int(r["iteration"]) for r in rows] == [0, 1]
    assert [int(r["env_steps"]) for r in rows] == [short, 2 * short]
    run = yaml.safe_load((tmp_path / "run.yaml").read_text())
    model = "model.pt" if algo == "ppo-cma" else "model.zip"
    assert run["steps"] == 2 * short and run["resumed"] == [{"from": model, "env_steps": short}]
    if algo == "ppo-cma":
        state = torch.load(tmp_path / model, weights_only=False)
        assert state["env_steps"] == 2 * short and len(state["history"]) == 2
        minibatches = load_ppo_cma_config().minibatches_per_update
        for optimizer in state["optimizers"]:
            assert all(s["step"] == 2 * minibatches for s in optimizer["state"].values())
    else:
        from stable_baselines3 import PPO

        assert PPO.load(tmp_path / model, device="cpu").num_timesteps == 2 * short
    with pytest.raises(ValueError, match=f"trained {2 * short} steps already"):
        resume(tmp_path, 2 * short, echo=None)
