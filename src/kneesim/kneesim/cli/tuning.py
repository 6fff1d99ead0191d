"""The ``kneesim tune``, ``kneesim collect`` and ``kneesim train-offline`` subcommands and plots.

Registered on the umbrella parser by :func:`add_tuning_commands` (``kneesim.cli``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from knee_fsm_ic.impedance import PHASE_NAMES
from kneesim_core.phases import N_PHASES

from kneesim.plots import save_figure


def _load_common(args: argparse.Namespace):
    from knee_fsm_ic.features import load_targets
    from pice_tuner.config import load_tuner_config

    return load_tuner_config(args.config, args.preset), load_targets(args.task, args.targets)


def _initial(args: argparse.Namespace, config) -> np.ndarray:
    from knee_fsm_ic.factory import REFERENCE_IMPEDANCE
    from knee_fsm_ic.settings import load_controller_config

    from kneesim.sim.subject_start import ranges_around, subject_start
    from kneesim.sim.tuning import random_feasible_impedance

    if args.initial == "default":
        # Each controller's own default: the reference's plant-validation set, the FSM's config.
        if args.detector == "reference":
            return REFERENCE_IMPEDANCE.copy()
        return load_controller_config().impedance.to_set().as_array()
    ranges = None  # around the FSM default (ControllerConfig.initial_ranges)
    if args.initial in ("subject", "subject-random"):
        start, checks = subject_start(args.subject, args.task, args.seed, detector=args.detector)
        print(f"subject's start (stance x{checks[-1].stance_scale:g} after {len(checks)} candidates): "
              + " ".join(f"{k:.3g}/{th:.3g}/{c:.3g}" for k, th, c in start))
        if args.initial == "subject":
            return start
        ranges = ranges_around(start)
    impedance, checks = random_feasible_impedance(
        args.subject, args.task, args.seed, detector=args.detector, config=config,
        targets_path=args.targets, ranges=ranges,
    )
    print(f"initial impedance: feasible draw after {len(checks)} tries")
    return impedance


def _format_update(r, events) -> str:
    e = r.errors
    marks = " ".join(f"{PHASE_NAMES[p]}:{ev.kind}" for p, ev in events)
    imp = " ".join(f"{k:.3g}/{th:.3g}/{c:.3g}" for k, th, c in r.impedance)
    reset = ("RESET (missing phase) " if r.reset_reason.startswith("phase") else "RESET ") if r.reset else ""
    return (f"{r.index:4d} {r.t:7.1f}  eP " + " ".join(f"{v:+6.1f}" for v in e[:, 0])
            + "  eD% " + " ".join(f"{100 * v:+5.1f}" for v in e[:, 1])
            + "  g " + " ".join(f"{v:6.3f}" for v in r.cost)
            + f"  {reset}K/th/C {imp}" + (f"  [{marks}]" if marks else ""))


def _tune(args: argparse.Namespace) -> int:
    from gait_sim.subject import file_label
    from kneesim_core.config import ConfigError
    from pice_tuner.policy_bank import PolicyBank

    from kneesim.sim.tuning import run_trial

    try:
        config, targets = _load_common(args)
        subject = file_label(args.subject)  # a path names its files by the subject's name
        if args.policy == "random":
            bank = PolicyBank(config, seed=args.seed, meta={"subject": subject, "task": args.task})
        else:
            bank = PolicyBank.load(args.policy, config, seed=args.seed)
        initial = _initial(args, config)
    except (ConfigError, ValueError, OSError, RuntimeError) as error:
        print(f"kneesim tune: {error}", file=sys.stderr)
        return 2
    print("   k   t [s]  peak error [deg] STF STE SWF SWE     duration error [%]       "
          "stage cost            impedance K/theta_e/C per phase")
    trial = run_trial(args.subject, args.task, args.seed, bank, initial,
                      max_updates=args.max_updates, detector=args.detector,
                      progress=lambda r, ev: print(_format_update(r, ev), flush=True),
                      config=config, targets=targets)
    updated = [PHASE_NAMES[p] for p in trial.updated_phases]
    print(f"summary: {'SUCCESS' if trial.success else 'no success'} after {trial.n_updates} "
          f"updates; phases with online policy updates: {', '.join(updated) or 'none'}; "
          f"safety resets: {trial.resets} ({trial.counters.missing_phase_resets} for a missing "
          f"phase); falls: {trial.fell_at or 'none'}; "
          f"sim {trial.sim_time_s:.0f} s in {trial.wall_time_s:.1f} s wall")
    print(f"ended: {trial.end_reason}: {trial.end_message}")
    if trial.end_reason == "infeasible":
        print(f"kneesim tune: refused: {trial.end_message}", file=sys.stderr)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = f"{subject}_{args.task}_seed{args.seed}"
    bank.meta["source"] = "online"
    bank.save(out / f"policy_{stem}.npz")
    trial.samples({"subject": subject, "task": args.task, "created_by": "kneesim tune"}).save(
        out / f"samples_{stem}.npz", allow_nonfinite=False)
    for png in plot_trial(trial, targets, config, out, stem):
        print(f"plot: {png}")
    print(f"policies: {out / f'policy_{stem}.npz'}")
    return 0 if trial.success else 2 if trial.end_reason == "infeasible" else 1


def _collect(args: argparse.Namespace) -> int:
    from kneesim_core.config import ConfigError
    from pice_tuner.policy_bank import PolicyBank
    from pice_tuner.samples import SampleSet

    from kneesim.sim.tuning import run_trial

    try:
        config, targets = _load_common(args)
    except (ConfigError, ValueError, OSError) as error:
        print(f"kneesim collect: {error}", file=sys.stderr)
        return 2
    data = SampleSet.empty()
    for i in range(args.trials):
        seed = args.seed + i
        # Varied behaviour: a different random policy per trial, explored with its noise.
        bank = PolicyBank(config, seed=seed)
        try:
            initial = _initial(argparse.Namespace(**{**vars(args), "seed": seed}), config)
        except RuntimeError as error:
            print(f"kneesim collect: trial {i}: {error}", file=sys.stderr)
            return 1
        trial = run_trial(args.subject, args.task, seed, bank, initial,
                          max_updates=args.updates, detector=args.detector, config=config,
                          targets=targets)
        samples = trial.samples()
        data = data.concatenate(samples)
        print(f"trial {i}: {trial.n_updates} updates, {len(samples)} samples, "
              f"{trial.resets} resets, {trial.wall_time_s:.1f} s wall")
    data = type(data)(data.phase, data.x, data.u, data.g, data.x_next, meta={
        "subject": args.subject, "task": args.task, "created_by": "kneesim collect",
        "scaling": {"peak_error_deg": config.scaling.peak_error_deg,
                    "duration_error_fraction": config.scaling.duration_error_fraction},
    })
    data.save(args.out)
    print(f"{len(data)} samples ({', '.join(str(len(data.for_phase(p))) for p in range(4))} "
          f"per phase) -> {args.out}")
    return 0 if len(data) else 1


def _train_offline(args: argparse.Namespace) -> int:
    from kneesim_core.config import ConfigError
    from pice_tuner.config import load_tuner_config
    from pice_tuner.policy_bank import PolicyBank
    from pice_tuner.samples import SampleSet

    try:
        config = load_tuner_config(args.config, args.preset)
        data = SampleSet.load(args.data)
    except (ConfigError, ValueError, OSError) as error:
        print(f"kneesim train-offline: {error}", file=sys.stderr)
        return 2
    bank = PolicyBank(config, seed=args.seed, meta={k: data.meta.get(k) for k in ("subject", "task")})
    results = bank.pretrain(data)
    for p, result in enumerate(results):
        distances = " ".join(f"{d:.3g}" for d in result.distances)
        print(f"{PHASE_NAMES[p]}: {len(data.for_phase(p))} samples, {result.iterations} iterations, "
              f"converged {result.converged}, ||r_i - r_(i-1)||: {distances}")
    bank.save(args.output)
    print(f"policies -> {args.output}")
    return 0 if all(r.converged for r in results) else 1


def plot_trial(trial, targets, config, out: Path, stem: str) -> list[Path]:
    """The seed's Fig. 6-8 style plots of a trial; returns the PNG paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = np.arange(trial.n_updates)
    errors = np.array([r.errors for r in trial.updates]).reshape(-1, 4, 2)
    impedance = np.array([r.impedance for r in trial.updates]).reshape(-1, 4, 3)
    cost = np.array([r.cost for r in trial.updates]).reshape(-1, 4)
    loop = config.loop
    paths = []

    fig, axes = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for j, (ax, tol, scale, unit) in enumerate(zip(
            axes, (loop.tolerance_peak_deg, loop.tolerance_duration_fraction), (1, 100),
            ("peak error (deg)", "duration error (% cycle)"), strict=True)):
        ax.axhspan(-tol * scale, tol * scale, color="0.85", label="tolerated errors")
        for p in range(N_PHASES):
            ax.plot(k, errors[:, p, j] * scale, label=PHASE_NAMES[p])
        ax.set_ylabel(unit)
    axes[0].legend(fontsize=8, ncol=5)
    axes[1].set_xlabel("impedance update")
    fig.suptitle(f"{stem}: errors per phase")
    paths.append(_save(fig, out / f"tune_errors_{stem}.png"))

    fig, axes = plt.subplots(3, 4, figsize=(11, 6), sharex=True)
    for p in range(N_PHASES):
        for j, name in enumerate(("K (Nm/deg)", "theta_e (deg)", "C (Nms/deg)")):
            axes[j, p].plot(k, impedance[:, p, j])
            axes[j, p].set_ylabel(name) if p == 0 else None
        axes[0, p].set_title(PHASE_NAMES[p])
        axes[2, p].set_xlabel("impedance update")
    fig.suptitle(f"{stem}: impedance per phase")
    paths.append(_save(fig, out / f"tune_impedance_{stem}.png"))

    fig, axes = plt.subplots(N_PHASES, 1, figsize=(7, 7), sharex=True)
    for p in range(N_PHASES):
        peak = cost[:, p].max() if len(cost) else 1.0
        axes[p].plot(k, cost[:, p] / peak if peak > 0 else cost[:, p])
        axes[p].axhline(config.online.eps_b / peak if peak > 0 else 0, color="0.5", ls="--",
                        lw=1, label="cost tolerance")
        for index, phase, event in trial.events:
            if phase == p and event.kind == "update":
                axes[p].axvline(index, color="r", lw=0.8)
        axes[p].set_ylabel(f"{PHASE_NAMES[p]}")
    axes[0].set_title("normalised stage cost (red: policy updates)")
    axes[-1].set_xlabel("impedance update")
    paths.append(_save(fig, out / f"tune_cost_{stem}.png"))
    return paths


def _save(fig, path: Path) -> Path:
    return save_figure(fig, path, dpi=110)


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--subject", default="AB1", help="AB1, AB2, TF1, TF2 or a subject YAML")
    parser.add_argument("--task", default="treadmill", choices=["treadmill", "level_ground"])
    parser.add_argument("--detector", default="reference", choices=["reference", "ds", "threshold"],
                        help="phase source: ground-truth phases or the FSM's detector")
    parser.add_argument("--initial", default="random",
                        choices=["random", "default", "subject", "subject-random"],
                        help="random: feasible draw (seeded) around the FSM's default (the seed's "
                        "protocol); default: the controller's default; subject: the subject's own "
                        "target-free start (kneesim.sim.subject_start: scaled by body mass, walked, stance "
                        "adjusted); subject-random: feasible draw around the subject's start")
    _config_options(parser)
    parser.add_argument("--targets", default=None, help="targets YAML (default: packaged)")


def _config_options(parser: argparse.ArgumentParser) -> None:
    from pice_tuner.config import PRESETS

    parser.add_argument("--config", default=None, help="tuner YAML (instead of a preset)")
    parser.add_argument("--preset", default=None, choices=list(PRESETS),
                        help="packaged tuner preset: seed (the default, the seed's method) or "
                        "calibrated (the project's changes, config/tuner-calibrated.yaml)")


def add_tuning_commands(commands: argparse._SubParsersAction) -> None:
    """Register ``tune``, ``collect`` and ``train-offline`` on the umbrella parser."""
    tune = commands.add_parser(
        "tune", help="one PICE tuning trial: per-update lines, summary, policies, plots",
        description="Tune the twelve impedance parameters online with PICE from a random or "
        "pre-trained policy; print one line per impedance update, a summary, save the final "
        "policies (pice-policies/1 .npz) and the seed's Fig. 6-8 style plots. The summary says "
        "why the trial ended (success, cap, infeasible, fall, guard). Output files are named by the "
        "subject's name, also for a subject given as a path. Exit status: 0 success; 1 no success "
        "(cap, fall, guard); 2 bad input, or an initial impedance that is not safe for the subject "
        "(refused with the phase and the error measured).",
    )
    _common(tune)
    tune.add_argument("--policy", default="random", help="'random' or a policy file (.npz)")
    tune.add_argument("--seed", type=int, default=0, help="seed of plant, policies, initial")
    tune.add_argument("--max-updates", type=int, default=135, help="update cap (the seed: 135)")
    tune.add_argument("--out", default="out/tune", help="folder for policies, samples, plots")
    tune.set_defaults(run=_tune)

    collect = commands.add_parser(
        "collect", help="trials under varied random behaviour policies; save the samples",
        description="Run tuning trials under a different random policy each and save all "
        "transition samples (x, u, g, x') in the pice-samples/1 .npz format.",
    )
    _common(collect)
    collect.add_argument("--trials", type=int, default=5)
    collect.add_argument("--updates", type=int, default=30, help="impedance updates per trial")
    collect.add_argument("--seed", type=int, default=100, help="seed of the first trial")
    collect.add_argument("--out", required=True, help="sample file (.npz)")
    collect.set_defaults(run=_collect)

    train = commands.add_parser(
        "train-offline", help="offline PICE on a sample file; print the convergence per phase",
        description="Offline PICE (Algorithm 1) per phase on a pice-samples/1 file; prints "
        "||r_i - r_(i-1)|| per iteration and writes a pice-policies/1 file.",
    )
    train.add_argument("data", help="sample file written by kneesim collect")
    train.add_argument("-o", "--output", required=True, help="policy file (.npz)")
    _config_options(train)
    train.add_argument("--seed", type=int, default=0, help="exploration seed stored in the file")
    train.set_defaults(run=_train_offline)
