"""The ``kneesim tune``, ``kneesim collect`` and ``kneesim train-offline`` subcommands and plots.

Their arguments are in :mod:`kneesim.cli.parser`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from gait_sim.subject import file_label
from knee_fsm_ic.factory import REFERENCE_IMPEDANCE
from knee_fsm_ic.features import load_targets
from knee_fsm_ic.impedance import PHASE_NAMES
from knee_fsm_ic.settings import load_controller_config
from kneesim_core.config import ConfigError
from kneesim_core.phases import IMPEDANCE_SHAPE, N_PARAMS, N_PHASES, STATE_DIM
from pice_tuner.config import load_tuner_config
from pice_tuner.policy_bank import PolicyBank
from pice_tuner.samples import SampleSet

from kneesim.plots import pyplot, save_figure
from kneesim.sim.subject_start import ranges_around, subject_start
from kneesim.sim.tuning import random_feasible_impedance, run_trial


def _load_common(args: argparse.Namespace):
    return load_tuner_config(args.config, args.preset), load_targets(args.task, args.targets)


def _initial(args: argparse.Namespace, config) -> np.ndarray:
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


def tune(args: argparse.Namespace) -> int:
    """``kneesim tune``: 0 success, 1 no success (cap, fall, guard), 2 bad input or an unsafe start."""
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
    print(f"   k   t [s]  peak error [deg] {' '.join(PHASE_NAMES)}     duration error [%]       "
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


def collect(args: argparse.Namespace) -> int:
    """``kneesim collect``: 0 samples written, 1 none or a trial without a feasible start, 2 bad input."""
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
    print(f"{len(data)} samples ({', '.join(str(len(data.for_phase(p))) for p in range(N_PHASES))} "
          f"per phase) -> {args.out}")
    return 0 if len(data) else 1


def train_offline(args: argparse.Namespace) -> int:
    """``kneesim train-offline``: 0 every phase converged, 1 one did not, 2 bad input."""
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
    plt = pyplot()
    k = np.arange(trial.n_updates)
    errors = np.array([r.errors for r in trial.updates]).reshape(-1, N_PHASES, STATE_DIM)
    impedance = np.array([r.impedance for r in trial.updates]).reshape(-1, *IMPEDANCE_SHAPE)
    cost = np.array([r.cost for r in trial.updates]).reshape(-1, N_PHASES)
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

    fig, axes = plt.subplots(N_PARAMS, N_PHASES, figsize=(11, 6), sharex=True)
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
