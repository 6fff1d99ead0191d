"""Has Bullet's contact solver converged at the plant's iteration count?

Walks each subject on each task with the reference controller (ground-truth
phases, the plant test's) and with the FSM controller, at several values of
``Plant(solver_iterations=...)``, and prints per run the median peak features
P [deg] and durations D [fraction of the cycle] of the steady strides (the
first two left out), the median and largest loading peak [BW], the median
prosthetic stance fraction, and the cost of one physics step [us]. Where the
rows of two iteration counts agree, the solver had converged at the smaller.

Run: .venv/bin/python benchmarks/solver_iterations.py [--iterations 50 20 10 5] [--subjects AB1 ...]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from gait_sim.plant import Plant
from gait_sim.subject import load_subject, load_task, subject_names
from knee_fsm_ic.controller import FsmImpedanceController
from knee_fsm_ic.features import StrideFeatureTracker
from knee_fsm_ic.impedance import ImpedanceSet
from knee_fsm_ic.reference import GroundTruthPhaseController
from knee_fsm_ic.settings import load_controller_config
from kneesim.walk import DEFAULT_IMPEDANCE

TASKS = ("treadmill", "level_ground")


def run(subject: str, task: str, controller_name: str, iterations: int, seconds: float,
        seed: int) -> str:
    plant = Plant(load_subject(subject), load_task(task), seed=seed, solver_iterations=iterations)
    config = load_controller_config()
    if controller_name == "reference":
        controller = GroundTruthPhaseController.from_config(config)
        controller.set_impedance(ImpedanceSet.from_array(DEFAULT_IMPEDANCE))
    else:
        controller = FsmImpedanceController(config, body_weight_n=plant.body_weight)
    physics = plant._step_simulation
    physics_s = 0.0

    def timed_physics() -> None:
        nonlocal physics_s
        start = time.perf_counter()
        physics()
        physics_s += time.perf_counter() - start

    plant._step_simulation = timed_physics
    tracker, strides = StrideFeatureTracker(), []
    strikes, toe_offs, load, t = [], [], [], []
    torque, steps = 0.0, int(round(seconds / plant.dt))
    for _ in range(steps):
        sample = plant.step(torque)
        truth = plant.truth
        torque = controller.step(sample, truth) if controller_name == "reference" else controller.step(sample)
        stride = tracker.update(sample.t, math.degrees(sample.knee_angle), controller.phase)
        if stride is not None and stride.valid:
            strides.append(stride)
        strikes += [truth.t] if truth.heel_strike else []
        toe_offs += [truth.t] if truth.toe_off else []
        load.append(sample.pylon_load / plant.body_weight)
        t.append(truth.t)
        if truth.fallen:
            plant.close()
            return f"fell at {truth.t:.2f} s"
    plant.close()
    t, load, toe_offs = np.asarray(t), np.asarray(load), np.asarray(toe_offs)
    peaks, stances = [], []
    for start, end in zip(strikes[2:-1], strikes[3:], strict=True):
        peaks.append(load[(t >= start) & (t < end)].max())
        toe_off = toe_offs[(toe_offs > start) & (toe_offs < end)]
        stances += [(toe_off[0] - start) / (end - start)] if toe_off.size == 1 else []
    steady = strides[2:]
    P = np.nanmedian([s.peak_angle_deg for s in steady], axis=0)
    D = np.nanmedian([s.duration_fraction for s in steady], axis=0)
    return (" ".join(f"{v:5.1f}" for v in P) + "  " + " ".join(f"{v:5.3f}" for v in D)
            + f"  {np.median(peaks):4.2f} {max(peaks):4.2f}  {np.median(stances):5.3f}"
            + f"  {physics_s / steps * 1e6:5.1f}")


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
          f"{'load max':9s} {'stance':6s} {'us/step':>7s}")
    for subject in args.subjects:
        for task in args.tasks:
            for controller in ("reference", "fsm"):
                for iterations in args.iterations:
                    row = run(subject, task, controller, iterations, args.seconds, args.seed)
                    print(f"{subject:7s} {task:12s} {controller:10s} {iterations:4d}  {row}", flush=True)


if __name__ == "__main__":
    main()
