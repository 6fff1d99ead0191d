"""Has Bullet's contact solver converged at the plant's iteration count?

Walks each subject on each task with the reference controller (ground-truth
phases, the plant test's) and with the FSM controller (``kneesim.sim.walk.walk``),
at several values of ``Plant(solver_iterations=...)``, and prints per run the
median peak features P [deg] and durations D [fraction of the cycle] of the
steady strides (the first two left out), the median and largest loading peak
[BW] and the median prosthetic stance fraction (``kneesim.sim.walk.stride_table``).
Where the rows of two iteration counts agree, the solver had converged at the
smaller. What the iterations cost: ``benchmarks/plant_rtf.py --solver-iterations N``.

Run: .venv/bin/python benchmarks/solver_iterations.py [--iterations 50 20 10 5] [--subjects AB1 ...]
"""

from __future__ import annotations

import argparse

import numpy as np
from gait_sim.subject import subject_names
from kneesim.sim.walk import stride_table, walk

TASKS = ("treadmill", "level_ground")


def run(subject: str, task: str, detector: str, iterations: int, seconds: float, seed: int) -> str:
    plant, log = walk(subject, task, seconds, seed, detector=detector, solver_iterations=iterations)
    if log.fell_at is not None:
        return f"fell at {log.fell_at:.2f} s"
    steady = [row for row in stride_table(log, plant.body_weight) if row["valid"]][2:]
    strides = [s for s in log.strides if s.valid][2:]
    P = np.nanmedian([s.peak_angle_deg for s in strides], axis=0)
    D = np.nanmedian([s.duration_fraction for s in strides], axis=0)
    loads = [row["load_peak_bw"] for row in steady]
    stance = np.nanmedian([row["stance_fraction"] for row in steady])
    return (" ".join(f"{v:5.1f}" for v in P) + "  " + " ".join(f"{v:5.3f}" for v in D)
            + f"  {np.median(loads):4.2f} {max(loads):4.2f}  {stance:5.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", nargs="+", type=int, default=[50, 20, 10, 5])
    parser.add_argument("--subjects", nargs="+", default=subject_names())
    parser.add_argument("--tasks", nargs="+", default=list(TASKS))
    parser.add_argument("--seconds", type=float, default=30.0, help="walk per run [s]")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    print(f"{'subject':7s} {'task':12s} {'controller':10s} {'iter':>4s}  "
          f"{'P_STF  P_STE  P_SWF  P_SWE':27s} {'D_STF D_STE D_SWF D_SWE':24s} "
          f"{'load max':9s} {'stance':6s}")
    for subject in args.subjects:
        for task in args.tasks:
            for detector in ("reference", "ds"):
                for iterations in args.iterations:
                    row = run(subject, task, detector, iterations, args.seconds, args.seed)
                    print(f"{subject:7s} {task:12s} {detector:10s} {iterations:4d}  {row}", flush=True)


if __name__ == "__main__":
    main()
