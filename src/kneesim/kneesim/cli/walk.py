"""``kneesim walk``: a virtual subject walks at fixed impedance; a per-stride table and plots."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from gait_sim.subject import file_label
from knee_fsm_ic.features import load_targets
from kneesim_core.config import ConfigError
from kneesim_core.phases import PHASE_NAMES
from tqdm import tqdm

from kneesim.sim.walk import detection_report, plot_features, plot_walk, stride_table, walk


def run(args: argparse.Namespace) -> int:
    """``kneesim walk``: 0 the subject walked the whole time, 1 it fell, 2 bad input."""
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
    print(f"{'stride':>6} {'start s':>8} {'time s':>7} " + " ".join(f"{'P_' + n:>6}" for n in PHASE_NAMES)
          + f" {'load BW':>7} {'stance':>6} valid")
    for r in rows:
        print(f"{r['stride']:6d} {r['start_s']:8.2f} {r['duration_s']:7.3f} "
              + " ".join(f"{r[f'P_{n}_deg']:6.1f}" for n in PHASE_NAMES)
              + f" {r['load_peak_bw']:7.2f} {r['stance_fraction']:6.1%} {'yes' if r['valid'] else 'no'}")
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
