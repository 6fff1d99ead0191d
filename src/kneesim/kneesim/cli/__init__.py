"""The ``kneesim`` command line."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np


def _walk(args: argparse.Namespace) -> int:
    from gait_sim.subject import file_label
    from knee_fsm_ic.features import load_targets
    from kneesim_core.config import ConfigError
    from tqdm import tqdm

    from kneesim.sim.walk import detection_report, plot_features, plot_walk, stride_table, walk

    try:
        with tqdm(total=args.seconds, unit="sim s", disable=not sys.stderr.isatty()) as bar:
            def progress(t: float) -> None:
                bar.n = round(t, 1)
                bar.refresh()

            plant, log = walk(args.subject, args.task, args.seconds, args.seed, progress=progress,
                              detector=args.detector, person=args.person)
        targets = load_targets(args.task)
    except ConfigError as error:
        print(f"kneesim walk: {error}", file=sys.stderr)
        return 2
    rows = stride_table(log, plant.body_weight)
    print(f"{'stride':>6} {'start s':>8} {'time s':>7} {'P_STF':>6} {'P_STE':>6} {'P_SWF':>6} "
          f"{'P_SWE':>6} {'load BW':>7} {'stance':>6} valid")
    for r in rows:
        print(f"{r['stride']:6d} {r['start_s']:8.2f} {r['duration_s']:7.3f} {r['P_STF_deg']:6.1f} "
              f"{r['P_STE_deg']:6.1f} {r['P_SWF_deg']:6.1f} {r['P_SWE_deg']:6.1f} "
              f"{r['load_peak_bw']:7.2f} {r['stance_fraction']:6.1%} {'yes' if r['valid'] else 'no'}")
    valid = [r for r in rows if r["valid"]]
    if valid:
        durations = np.array([r["duration_s"] for r in valid])
        expected = plant.human.expected_stride_time(plant.task.speed_m_s)
        print(f"strides: {len(valid)} valid of {len(rows)}; stride time {durations.mean():.3f} "
              f"+- {durations.std():.3f} s (expected {expected:.3f} s)")
    if args.detector != "reference":
        for name, match in detection_report(log).items():
            print(f"detected {name} ({args.detector}) vs ground truth: median |error| "
                  f"{1e3 * match.median_abs_error_s:.1f} ms over {match.errors_s.size}, "
                  f"{match.missed} missed, {match.extra} extra")
        for fault in log.faults:
            print(f"fault at t = {fault.t:.2f} s: {fault.kind}: {fault.message}")
    if log.fell_at is not None:
        print(f"the subject fell at t = {log.fell_at:.2f} s")
    out = Path(args.out)
    subject = plant.subject.name  # a subject given as a path is named by its name, not the path
    name = f"{file_label(args.subject)}_{args.task}_{args.detector}"
    name += "" if args.person == "scripted" else f"_{args.person}"
    walk_png = plot_walk(log, targets, out / f"walk_{name}.png",
                         f"{subject}, {args.task}, {args.detector}: knee angle over the gait cycle")
    features_png = plot_features(log, targets, out / f"features_{name}.png",
                                 f"{subject}, {args.task}, {args.detector}: per-stride features")
    print(f"plots: {walk_png} {features_png}")
    return 0 if log.fell_at is None else 1


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="kneesim",
        description="Emulate a powered knee prosthesis: a walking plant, its FSM impedance "
        "controller and the PICE tuner.",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    walk = commands.add_parser(
        "walk", help="walk a virtual subject with fixed impedance; per-stride table and plots",
        description="Walk a virtual subject with the default impedance under the FSM impedance "
        "controller (or the ground-truth-phase reference), print a per-stride table (stride "
        "time, feature angles, loading peak) and the detected gait events against the ground "
        "truth, and write two PNGs: the knee angle against percent gait cycle (mean +- SD) with "
        "the detected phase boundaries, the normative curve and the target points, above a time "
        "trace of the last seconds on the detected phases; and the per-stride features P, D "
        "against their targets.",
    )
    walk.add_argument("--subject", default="AB1", help="AB1, AB2, TF1, TF2 or a subject YAML")
    walk.add_argument("--task", default="treadmill", choices=["treadmill", "level_ground"])
    walk.add_argument("--seconds", type=float, default=60.0, help="simulated time [s]")
    walk.add_argument("--seed", type=int, default=0, help="seed of variability and noise")
    walk.add_argument("--detector", default="ds", choices=["ds", "threshold", "reference"],
                      help="FSM gait-event detector: ds (Dempster-Shafer, default) or threshold "
                      "(the lab's hard rules); reference: phases from the simulator's ground truth")
    walk.add_argument("--person", default="scripted", choices=["scripted", "reactive", "reflex"],
                      help="the plant's person: scripted (reference-stride playback, default), "
                      "reactive (SIMBICON-style) or reflex (Geyer-Herr muscle reflexes), both "
                      "physics-driven (issue 19) and at the published-range impedance")
    walk.add_argument("--out", default="out/walk", help="folder for the plots")
    walk.set_defaults(run=_walk)
    from kneesim.cli import drl, subjects
    from kneesim.ros_tools import bag, launch, topic

    topic.add_cli(commands)
    bag.add_cli(commands)
    launch.add_cli(commands)
    drl.add_cli(commands)
    subjects.add_cli(commands)
    from kneesim.cli.tuning import add_tuning_commands

    add_tuning_commands(commands)
    from kneesim.experiments.suite import add_cli as add_experiment_command

    add_experiment_command(commands)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except BrokenPipeError:
        # The reader went away (`kneesim bag info BAG | head`): stop quietly, as ros2cli does.
        # Python flushes stdout again at exit; pointing it at /dev/null keeps that quiet too.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, what a shell reports for a writer killed by the pipe
