"""Train the deep-RL agents and report them as the thesis does (``kneesim drl train|eval|export|check``).

``train`` runs :func:`drl_agents.train.train`; ``export`` runs :func:`drl_agents.train.export_run`
(a finished run's model without its training state, small enough to commit). ``eval`` runs
:func:`drl_agents.evaluate.evaluate` on one or more runs (and a random policy as the
baseline), prints Tables V-VII and writes, to ``--out``:

* ``tables.md`` and ``evaluation.json`` (the same numbers, and the provenance: commit, date and
  the fingerprint of :data:`kneesim.experiments.provenance.DRL_COMPONENTS`, which ``check``
  compares with the tree's);
* ``fig4_learning_curves.png``: mean episode reward and duration per training
  iteration against the episodes trained (``progress.csv``);
* ``fig5_kinematics.png``: the six leg joint angles against the gait phase, each run's
  mean over all evaluated steps, on the reference and its +-25 deg band (the imitation
  bonus's interval, the thesis's grey area), and the ground reaction forces (the clip
  has none to compare with);
* ``fig6_actuators.png``: each actuator's torque against time in the episode, the mean
  over the episodes still running.

The drl extra (torch, stable-baselines3) must be installed: ``pip install -e '.[drl]'``
(``make`` installs it).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

import numpy as np
from gait_sim.subject import anthropometry, load_subject
from kneesim_core.config import ConfigError

from kneesim.experiments import provenance
from kneesim.plots import pyplot, save_figure

# The drl extra (torch, stable-baselines3, gymnasium) is optional: without it both commands say
# how to install it instead of failing on import.
try:
    import torch
    from drl_agents.body import LEG_JOINTS
    from drl_agents.env import ACTUATOR_NAMES, CONTROL_DT_S, load_env_config
    from drl_agents.evaluate import (
        Evaluation,
        evaluate,
        format_tables,
        load_env_config_of,
        phase_profile,
        random_policy,
        resolve_run,
        run_episodes,
    )
    from drl_agents.reference import ImitationReference
    from drl_agents.train import export_run, resume, train
except ModuleNotFoundError as error:
    MISSING_EXTRA: ModuleNotFoundError | None = error
else:
    MISSING_EXTRA = None

BAND_DEG = 25.0
COLOURS = ("tab:red", "tab:blue", "tab:green", "tab:purple", "tab:orange")
RANDOM_COLOUR = "tab:olive"
SMOOTHING = 20  # iterations in the learning curves' running mean


def _missing_extra(command: str, error: ModuleNotFoundError) -> int:
    print(f"kneesim drl {command}: {error.name} is missing; install the drl extra: pip install -e '.[drl]'",
          file=sys.stderr)
    return 2


def train_command(args: argparse.Namespace) -> int:
    """``kneesim drl train``: 0 trained, 2 bad input or no drl extra."""
    if MISSING_EXTRA is not None:
        return _missing_extra("train", MISSING_EXTRA)
    torch.set_num_threads(args.threads)
    try:
        if args.resume:
            model = resume(args.out, args.steps, checkpoint_every=args.checkpoint_every)
        elif args.algo is None:
            raise ValueError("--algo is required for a new run (ppo or ppo-cma)")
        else:
            env_config = load_env_config(args.env_config)
            model = train(args.algo, args.steps, args.seed, args.out, env_config, n_envs=args.envs,
                          checkpoint_every=args.checkpoint_every)
    except (ConfigError, ValueError, FileNotFoundError) as error:
        print(f"kneesim drl train: {error}", file=sys.stderr)
        return 2
    print(f"model: {model}\nlearning curve: {Path(args.out) / 'progress.csv'}\n"
          f"evaluate: kneesim drl eval {args.out}")
    return 0


def export_command(args: argparse.Namespace) -> int:
    """``kneesim drl export``: 0 copied, 2 no finished run or no drl extra."""
    if MISSING_EXTRA is not None:
        return _missing_extra("export", MISSING_EXTRA)
    try:
        model = export_run(args.source, args.out)
    except FileNotFoundError as error:
        print(f"kneesim drl export: {error}", file=sys.stderr)
        return 2
    print(f"model: {model} ({model.stat().st_size / 1e6:.2f} MB)")
    return 0


def eval_command(args: argparse.Namespace) -> int:
    """``kneesim drl eval``: 0 evaluated, 2 bad input or no drl extra."""
    if MISSING_EXTRA is not None:
        return _missing_extra("eval", MISSING_EXTRA)
    torch.set_num_threads(args.threads)
    try:
        evaluations = [evaluate(run, args.episodes, args.seed, deterministic=not args.stochastic)
                       for run in args.runs]
        env_config = load_env_config_of(resolve_run(args.runs[0])[0])
    except (FileNotFoundError, ConfigError, ValueError, KeyError) as error:
        print(f"kneesim drl eval: {error}", file=sys.stderr)
        return 2
    baseline = Evaluation("random policy", run_episodes(random_policy(args.seed, env_config), args.episodes,
                                                        args.seed, env_config))
    everything = [*evaluations, baseline]
    reference_speed = ImitationReference(anthropometry(load_subject(env_config.subject))).speed
    tables = format_tables(everything, reference_speed)
    print(tables)
    out = Path(args.out) if args.out else Path(args.runs[0]) / "eval"
    out.mkdir(parents=True, exist_ok=True)
    (out / "tables.md").write_text(tables)
    summary = {ev.name: ev.summary() for ev in everything}
    (out / "evaluation.json").write_text(json.dumps({"runs": [str(r) for r in args.runs],
                                                     "episodes": args.episodes, "seed": args.seed,
                                                     "reference_speed_m_s": reference_speed,
                                                     "deterministic": not args.stochastic,
                                                     "results": summary,
                                                     "provenance": provenance.provenance(
                                                         None, provenance.DRL_COMPONENTS)}, indent=2))
    names = [ev.name for ev in evaluations]
    figures = [plot_learning_curves(args.runs, names, out / "fig4_learning_curves.png"),
               plot_kinematics(everything, out / "fig5_kinematics.png"),
               plot_actuators(everything, out / "fig6_actuators.png")]
    print("wrote " + " ".join(str(p) for p in [out / "tables.md", out / "evaluation.json", *figures]))
    return 0


def check_command(args: argparse.Namespace) -> int:
    """``kneesim drl check``: 0 when ``--out``'s evaluation matches the tree, 1 when it does not, 2 none."""
    path = Path(args.out) / "evaluation.json"
    if not path.exists():
        print(f"kneesim drl check: no {path} (kneesim drl eval RUN ... --out {args.out} writes it)",
              file=sys.stderr)
        return 2
    stale = provenance.stale_components(json.loads(path.read_text()).get("provenance"),
                                        provenance.fingerprint(provenance.DRL_COMPONENTS))
    print(f"{path}: " + ("up to date" if not stale else f"out of date ({', '.join(stale)} changed)"))
    return 1 if stale else 0


def _colour(k: int, ev: Evaluation) -> str:
    return RANDOM_COLOUR if ev.name == "random policy" else COLOURS[k % len(COLOURS)]


def _progress_rows(run: str | Path) -> list[dict[str, float]]:
    path = resolve_run(run)[0] / "progress.csv"
    with path.open() as file:
        return [{key: float(value) for key, value in row.items()} for row in csv.DictReader(file)]


def plot_learning_curves(runs: list[str | Path], names: list[str], path: Path) -> Path:
    """Fig. 4: mean episode reward and duration per iteration against the episodes trained."""
    plt = pyplot()
    fig, (ax_reward, ax_duration) = plt.subplots(1, 2, figsize=(11, 4))
    for k, (run, name) in enumerate(zip(runs, names, strict=True)):
        rows = [r for r in _progress_rows(run) if not math.isnan(r["mean_return"])]
        episodes = np.cumsum([r["episodes"] for r in rows])
        colour = COLOURS[k % len(COLOURS)]
        for ax, key in ((ax_reward, "mean_return"), (ax_duration, "mean_duration_s")):
            values = np.array([r[key] for r in rows])
            # Per-iteration means are noisy (a few long episodes an iteration): faint, with a
            # running mean over SMOOTHING iterations on top.
            ax.plot(episodes, values, color=colour, alpha=0.3, lw=0.8, marker="." if len(rows) < 30 else None)
            if len(rows) >= SMOOTHING:
                smooth = np.convolve(values, np.ones(SMOOTHING) / SMOOTHING, mode="valid")
                ax.plot(episodes[SMOOTHING - 1:], smooth, color=colour, lw=1.8, label=name)
            else:
                ax.plot([], [], color=colour, label=name)
    ax_reward.set(xlabel="episodes trained", ylabel="mean episode reward", title="reward per episode")
    ax_duration.set(xlabel="episodes trained", ylabel="mean episode duration [s]",
                    title="episode duration")
    for ax in (ax_reward, ax_duration):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return save_figure(fig, path)


def plot_kinematics(evaluations: list[Evaluation], path: Path) -> Path:
    """Fig. 5: leg joint angles over the gait phase on the reference +-25 deg band; ground forces."""
    plt = pyplot()
    fig, axes = plt.subplots(2, 4, figsize=(15, 6.5))
    angle_axes = [axes[0, 0], axes[0, 1], axes[0, 2], axes[1, 0], axes[1, 1], axes[1, 2]]
    centres, _, reference_mean = evaluations[0].angle_profiles()
    profiles = [ev.angle_profiles()[1] for ev in evaluations]
    percent = 100.0 * centres
    for j, (ax, joint) in enumerate(zip(angle_axes, LEG_JOINTS, strict=True)):
        ax.fill_between(percent, reference_mean[:, j] - BAND_DEG, reference_mean[:, j] + BAND_DEG,
                        color="0.85", label="reference +-25 deg")
        ax.plot(percent, reference_mean[:, j], color="black", lw=1, label="reference")
        for k, (ev, mean) in enumerate(zip(evaluations, profiles, strict=True)):
            ax.plot(percent, mean[:, j], color=_colour(k, ev), lw=1.5, label=ev.name)
        ax.set(title=joint.replace("_", " "), xlabel="gait cycle [%]", ylabel="angle [deg]")
        ax.grid(alpha=0.3)
    angle_axes[0].legend(fontsize=7)
    for ax, component, label in ((axes[0, 3], 0, "fore-aft"), (axes[1, 3], 1, "vertical")):
        for k, ev in enumerate(evaluations):
            phase = np.concatenate([e.phase for e in ev.episodes])
            force = np.concatenate([e.ground_force for e in ev.episodes])
            _, mean = phase_profile(force, phase)
            colour = _colour(k, ev)
            ax.plot(percent, mean[:, component], color=colour, lw=1.5, label=f"{ev.name}, sound")
            ax.plot(percent, mean[:, 2 + component], color=colour, lw=1.5, ls="--", label="prosthetic")
        ax.set(title=f"{label} ground reaction force", xlabel="gait cycle [%]", ylabel="force [body weights]")
        ax.grid(alpha=0.3)
    axes[1, 3].legend(fontsize=7)
    fig.suptitle("Kinematics against the imitation reference (mean over all evaluated steps, by gait phase)")
    return save_figure(fig, path)


def plot_actuators(evaluations: list[Evaluation], path: Path) -> Path:
    """Fig. 6: each actuator's torque against time in the episode, mean over running episodes."""
    plt = pyplot()
    fig, axes = plt.subplots(2, 5, figsize=(17, 6), sharex=True)
    for k, ev in enumerate(evaluations):
        longest = max(len(e.torque) for e in ev.episodes)
        total = np.zeros((longest, len(ACTUATOR_NAMES)))
        running = np.zeros(longest)
        for e in ev.episodes:
            total[: len(e.torque)] += e.torque
            running[: len(e.torque)] += 1
        mean = total / running[:, None]
        time = CONTROL_DT_S * np.arange(1, longest + 1)
        for a, ax in enumerate(axes.flat):
            ax.plot(time, mean[:, a], color=_colour(k, ev), lw=1, label=ev.name)
    for a, ax in enumerate(axes.flat):
        ax.set(title=ACTUATOR_NAMES[a].replace("_", " "), ylabel="|torque| [Nm]")
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("time in episode [s]")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("Actuator torques, mean over the episodes still running")
    return save_figure(fig, path)
