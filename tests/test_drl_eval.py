"""`kneesim drl eval`: Tables V-VII and Figs. 4-6 of trained runs (issue 6)."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="needs the drl extra: pip install -e '.[drl]'")

from drl_agents.evaluate import evaluate, format_tables, load_policy, run_episodes  # noqa: E402
from drl_agents.reference import ImitationReference  # noqa: E402
from drl_agents.train import train  # noqa: E402
from gait_sim.subject import anthropometry, load_subject  # noqa: E402

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A PPO-CMA run of one short iteration and a PPO run of one rollout, checkpoint halfway."""
    root = tmp_path_factory.mktemp("drl")
    train("ppo-cma", 400, 5, root / "cma", echo=None)
    train("ppo", 4096, 5, root / "ppo", checkpoint_every=2048, echo=None)
    return root


def test_eval_command_prints_tables_and_writes_figures(runs, tmp_path, capsys) -> None:
    from kneesim.cli import main
    from kneesim.cli.drl import README_BEGIN, README_END, readme_block

    checkpoint = runs / "ppo" / "checkpoints" / "model_2048_steps.zip"
    out = tmp_path / "eval"
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\n{README_BEGIN}\nold table\n{README_END}\n\nafter\n")
    assert main(["drl", "eval", str(runs / "cma"), str(runs / "ppo"), str(checkpoint), "--episodes", "3",
                 "--out", str(out), "--readme", str(readme)]) == 0
    printed = capsys.readouterr().out
    for table in ("Table V", "Table VI", "Table VII"):
        assert table in printed
    report = json.loads((out / "evaluation.json").read_text())
    results = report["results"]
    assert list(results) == ["PPO-CMA+IL (cma)", "PPO+IL (ppo)", "PPO+IL (model_2048_steps.zip)",
                             "random policy"]
    for row in results.values():
        assert row["episodes"] == 3
        assert 0.005 <= row["duration_mean_s"] <= 10.0
        assert 0.0 < row["angle_sum_deg"] < 6 * 180.0
        assert row["actuator_sum_nm"] == pytest.approx(sum(v for k, v in row.items()
                                                           if k.endswith("_nm") and k != "actuator_sum_nm"))
    # Table V's rows carry the JSON's numbers.
    assert f"{results['random policy']['duration_mean_s']:.3f}" in (out / "tables.md").read_text()
    for figure in ("fig4_learning_curves.png", "fig5_kinematics.png", "fig6_actuators.png"):
        assert (out / figure).stat().st_size > 20_000
    # The README's block is what the JSON renders: each agent's trained steps, durations and distance.
    text = readme.read_text()
    assert readme_block(report) in text and "old table" not in text and text.endswith("\n\nafter\n")
    assert f"`{report['command']}` at commit" in text and "--readme" in report["command"]
    assert [r.get("trained_steps") for r in results.values()] == [400, 4096, 2048, None]
    duration = results["PPO+IL (ppo)"]["duration_mean_s"]
    assert f"| PPO+IL (ppo) | 0.004096M | {duration:.2f} | " in text
    # The evaluation records what it depends on; `drl check` compares it with the tree, and names
    # the component an older evaluation was made on.
    assert list(report["provenance"]["fingerprint"]) == ["core", "body", "drl"]
    assert "tuner_preset" not in report["provenance"]
    capsys.readouterr()
    assert main(["drl", "check", "--out", str(out)]) == 0
    assert "up to date" in capsys.readouterr().out
    report["provenance"]["fingerprint"]["drl"] = "0" * 16
    (out / "evaluation.json").write_text(json.dumps(report))
    assert main(["drl", "check", "--out", str(out)]) == 1
    assert "out of date (drl changed)" in capsys.readouterr().out
    assert main(["drl", "check", "--out", str(tmp_path / "none")]) == 2
    assert "kneesim drl eval" in capsys.readouterr().err


def test_evaluation_is_reproducible_and_its_tables_match_the_traces(runs) -> None:
    first = evaluate(runs / "cma", episodes=3, seed=7)
    second = evaluate(runs / "cma", episodes=3, seed=7)
    np.testing.assert_array_equal(first.durations_s, second.durations_s)
    np.testing.assert_array_equal(first.rewards, second.rewards)
    for trace in first.episodes:
        steps = len(trace.phase)
        assert trace.duration_s == pytest.approx(0.005 * steps)
        assert (trace.fall_reason is None) == (steps == 2000)
        # Started at the reference speed (about 1 m/s), a body falling within seconds moves little.
        assert abs(trace.distance_m) < 2.0 * trace.duration_s + 0.2
    summary = first.summary()
    assert summary["speed_mean_m_s"] == pytest.approx(np.mean(first.distances_m / first.durations_s))
    errors = np.concatenate([t.angle_errors for t in first.episodes])
    np.testing.assert_allclose(first.angle_difference_deg, np.degrees(np.abs(errors).mean(axis=0)))
    assert "| PPO-CMA+IL (cma) | 3 |" in format_tables([first])


def test_evaluated_reference_is_the_imitation_clip_at_the_episode_time(runs) -> None:
    """angles - angle_errors of a trace is the reference at each step's time and start phase."""
    policy, _, env_config = load_policy(runs / "cma")
    trace = run_episodes(policy, 1, seed=11, env_config=env_config)[0]
    reference = ImitationReference(anthropometry(load_subject(env_config.subject)))
    start = trace.phase[0] - 0.005 / reference.stride_time
    for k in (0, len(trace.phase) // 2, len(trace.phase) - 1):
        expected = reference.at(0.005 * (k + 1), start % 1.0)
        np.testing.assert_allclose(trace.angles[k] - trace.angle_errors[k], expected.angles, atol=1e-5)
        assert trace.phase[k] == pytest.approx(expected.phase)


def test_eval_refuses_what_is_not_a_finished_run(runs, tmp_path, capsys) -> None:
    from kneesim.cli import main

    assert main(["drl", "eval", str(tmp_path)]) == 2
    assert "no run.yaml" in capsys.readouterr().err
    unfinished = tmp_path / "unfinished"
    unfinished.mkdir()
    (unfinished / "run.yaml").write_text((runs / "cma" / "run.yaml").read_text())
    assert main(["drl", "eval", str(unfinished)]) == 2
    assert "checkpoints" in capsys.readouterr().err
    assert main(["drl", "eval", str(runs / "cma"), "--episodes", "0"]) == 2


def test_ppo_evaluation_replays_the_training_stack(runs) -> None:
    """The loaded PPO policy, in the evaluation's environment, does what SB3 does on the training's
    wrappers (action rescaling, observation normalisation) from the same start."""
    from drl_agents.train import load_env_config_of, make_vec_envs
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    run = runs / "ppo"
    trace = evaluate(run, episodes=1, seed=21).episodes[0]
    envs = VecNormalize.load(str(run / "vecnormalize.pkl"),
                             make_vec_envs(load_env_config_of(run), 1, seed=21, rescale_actions=True))
    envs.training, envs.norm_reward = False, False
    model = PPO.load(run / "model.zip", device="cpu")
    obs, total, steps = envs.reset(), 0.0, 0
    while True:
        obs, reward, done, _ = envs.step(model.predict(obs, deterministic=True)[0])
        total, steps = total + float(reward[0]), steps + 1
        if done[0]:
            break
    envs.close()
    assert steps == len(trace.phase)
    assert total == pytest.approx(trace.reward, rel=1e-5)


def test_an_exported_run_acts_as_the_run_and_is_smaller(runs, tmp_path, capsys) -> None:
    """What ships in the repository: the final model without the training state, the same policy."""
    from kneesim.cli import main

    rng = np.random.default_rng(0)
    for name in ("cma", "ppo"):
        assert main(["drl", "export", str(runs / name), "--out", str(tmp_path / name)]) == 0
        original, exported = load_policy(runs / name)[0], load_policy(tmp_path / name)[0]
        for obs in rng.normal(size=(5, 42)):
            np.testing.assert_array_equal(exported(obs), original(obs))
    assert (tmp_path / "cma" / "model.pt").stat().st_size < (runs / "cma" / "model.pt").stat().st_size
    assert (tmp_path / "ppo" / "vecnormalize.pkl").is_file() == (runs / "ppo" / "vecnormalize.pkl").is_file()
    assert main(["drl", "export", str(runs / "ppo" / "checkpoints"), "--out", str(tmp_path / "x")]) == 2
    assert "not a training run" in capsys.readouterr().err
