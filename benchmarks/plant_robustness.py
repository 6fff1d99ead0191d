"""Does every subject and task walk from the tuner's random initial impedances? Issue 19's robustness.

Per subject and task, ``--draws`` random initial impedances drawn as a tuning trial draws
them (:func:`kneesim.sim.tuning.random_feasible_impedance`: uniform within the initial
ranges, with numpy.random.default_rng([seed, 7]), each candidate walked 30 strides by
:func:`~kneesim.sim.tuning.check_feasible` on the trial's plant seed and controller and
kept if it is feasible), draw i on trial seed ``--first-seed`` + i; then each kept
impedance walks ``--seconds`` with the FSM (``--detector``) on that plant seed. Prints per
draw what was kept or why none was, and how the walk ended (the time and the plant's fall
reason); per case, how many of the draws walked the whole time.

The initial ranges: around the person's default impedance with the controller
configuration's spread (:func:`kneesim.sim.subject_start.ranges_around`, K and C x0.6-1.4,
theta_e -+4 to 9 deg); for the reactive person around knee_fsm_ic.factory.PUBLISHED_IMPEDANCE,
for the scripted one the configuration's own (ControllerConfig.initial_ranges).

``--feasible`` says what feasible means: ``walking`` (the default; the seed's "randomly
selected, but feasible for walking"): no fall in the check's 30 strides and at most one
invalid stride; ``tuner`` (this project's tuner, kneesim.sim.tuning): also every mean peak
error within 0.75 x the safety range of the task's targets, so that a trial could start
there. A draw for which no candidate in ``--max-tries`` is feasible is reported with the
tuner's reasons.

A fall ends a walk with its time and reason (``WalkLog.fell_at``, ``WalkLog.fall_reason``);
an exception is a bug, and is printed with its type and message as the draw's outcome
rather than ending the run.

Run: .venv/bin/python benchmarks/plant_robustness.py [--draws 20] [--subjects AB1 AB2 TF1 TF2]
     [--tasks treadmill level_ground] [--seconds 120] [--person reactive|scripted]
     [--reactive-gains both_tasks|...] [--feasible tuner|walking] [--max-tries 30]
A partial run in minutes: --draws 2 --subjects AB1 --tasks treadmill --seconds 30
"""

from __future__ import annotations

import argparse
import math
import time
from collections import Counter

import numpy as np
from gait_sim.subject import subject_names
from knee_fsm_ic.factory import PUBLISHED_IMPEDANCE
from knee_fsm_ic.impedance import ImpedanceSet
from kneesim.sim.subject_start import ranges_around
from kneesim.sim.tuning import NoFeasibleImpedanceError, random_feasible_impedance
from kneesim.sim.walk import walk
from plant_physiology import REACTIVE_GAINS, TASKS

PERSONS = ("reactive", "scripted")
# check_feasible's margin on the safety range of the peak errors: the tuner's, or none.
FEASIBLE_MARGIN = {"tuner": 0.75, "walking": math.inf}


def draw_and_walk(args: argparse.Namespace, subject: str, task: str, seed: int) -> dict:
    """One draw: the kept impedance and the refused candidates' reasons, then its walk's end."""
    ranges = ranges_around(PUBLISHED_IMPEDANCE) if args.person == "reactive" else None
    gains = REACTIVE_GAINS[args.reactive_gains]
    try:
        impedance, checks = random_feasible_impedance(
            subject, task, seed, detector=args.detector, max_tries=args.max_tries, ranges=ranges,
            person=args.person, reactive_gains=gains, margin=FEASIBLE_MARGIN[args.feasible])
    except NoFeasibleImpedanceError as error:  # the tuner's own message says why
        return {"outcome": "no draw", "message": str(error), "checks": error.checks}
    refused = Counter("fall" if c.reason.startswith("fell") else c.reason.split(" ")[0]
                      for c in checks[:-1])
    _, log = walk(subject, task, args.seconds, seed=seed, person=args.person,
                  impedance=ImpedanceSet.from_array(impedance), detector=args.detector, reactive_gains=gains)
    walked = log.fell_at if log.fell_at is not None else log.t[-1]
    return {"outcome": "walked" if log.fell_at is None else "fell", "walked_s": walked,
            "reason": log.fall_reason, "impedance": impedance, "refused": refused, "checks": checks}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=20)
    parser.add_argument("--first-seed", type=int, default=0, help="trial seed of the first draw")
    parser.add_argument("--subjects", nargs="+", default=subject_names())
    parser.add_argument("--tasks", nargs="+", choices=TASKS, default=list(TASKS))
    parser.add_argument("--seconds", type=float, default=120.0, help="per walk [s]")
    parser.add_argument("--person", choices=PERSONS, default="reactive")
    parser.add_argument("--reactive-gains", choices=REACTIVE_GAINS, default="both_tasks",
                        help="the reactive person's gains (benchmarks/plant_physiology.py's names)")
    parser.add_argument("--detector", default="ds", help="the FSM's detector of the check and the walk")
    parser.add_argument("--feasible", choices=FEASIBLE_MARGIN, default="walking")
    parser.add_argument("--max-tries", type=int, default=30, help="candidates per draw")
    args = parser.parse_args()
    gains = f", gains {args.reactive_gains}" if args.person == "reactive" else ""
    last = args.first_seed + args.draws - 1
    print(f"{args.person} person{gains}, FSM ({args.detector}), feasible: {args.feasible}; {args.draws} "
          f"draws (trial seeds {args.first_seed}-{last}) x {args.seconds:g} s", flush=True)
    summary = []
    for subject in args.subjects:
        for task in args.tasks:
            outcomes = []
            for seed in range(args.first_seed, args.first_seed + args.draws):
                start = time.perf_counter()
                try:
                    result = draw_and_walk(args, subject, task, seed)
                except Exception as error:  # noqa: BLE001 -- a bug to fix, reported as the draw's outcome
                    result = {"outcome": "exception", "message": f"{type(error).__name__}: {error}"}
                outcomes.append(result)
                wall = time.perf_counter() - start
                if result["outcome"] in ("walked", "fell"):
                    refused = ", ".join(f"{why} {n}" for why, n in result["refused"].most_common()) or "none"
                    end = (f"walked {result['walked_s']:.1f} s" if result["outcome"] == "walked"
                           else f"fell at {result['walked_s']:.1f} s: {result['reason']}")
                    detail = (f"{end}; impedance {np.round(result['impedance'], 4).tolist()}; "
                              f"refused candidates: {refused}")
                else:
                    detail = f"{result['outcome']}: {result['message']}"
                print(f"{subject:4s} {task:12s} seed {seed:2d}: {detail} ({wall:.0f} s wall)", flush=True)
            walked = sum(r["outcome"] == "walked" for r in outcomes)
            checks = [c for r in outcomes for c in r.get("checks", [])]
            fell_in_check = sum(1 for c in checks if not c.accepted and c.reason.startswith("fell"))
            falls = [f"{r['walked_s']:.1f} s ({r['reason']})" for r in outcomes if r["outcome"] == "fell"]
            other = Counter(r["outcome"] for r in outcomes if r["outcome"] not in ("walked", "fell"))
            summary.append((subject, task, walked, falls, other, f"{fell_in_check} of {len(checks)}"))
    print(f"\n| subject | task | walked {args.seconds:g} s | falls (time, reason) "
          "| candidates that fell in the 30-stride check | no feasible draw / exception |")
    print("|---|---|---|---|---|---|")
    for subject, task, walked, falls, other, refused in summary:
        print(f"| {subject} | {task} | {walked} of {args.draws} | {'; '.join(falls) or '-'} | {refused} | "
              f"{other.get('no draw', 0)} / {other.get('exception', 0)} |")


if __name__ == "__main__":
    main()
