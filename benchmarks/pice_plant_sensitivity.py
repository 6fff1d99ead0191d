"""How the plant's knee features respond to each impedance parameter (AB1 treadmill).

Walks the plant with ground-truth phases for ``--seconds`` per setting: the
walking default (knee_fsm_ic.factory.REFERENCE_IMPEDANCE) and one parameter changed at a
time by the given steps, and prints the mean feature errors against the task's
targets (strides 3 onwards) and their change from the default. This is the
measurement behind the closed-loop finding that the swing flexion peak barely
moves with the SWF impedance.

Run: .venv/bin/python benchmarks/pice_plant_sensitivity.py [--phase 2] [--seconds 14]
"""

from __future__ import annotations

import argparse

import numpy as np
from knee_fsm_ic.factory import REFERENCE_IMPEDANCE
from knee_fsm_ic.features import average_features, load_targets
from knee_fsm_ic.impedance import ImpedanceSet
from kneesim.sim.walk import walk

NAMES = ("K", "theta_e", "C")
# Per parameter: the multiples of the seed's unit action step that are tried.
STEPS = {0: (0.05, 0.1, 0.35), 1: (5.0, -10.0), 2: (0.016, 0.046, 0.096)}


def features(impedance: np.ndarray, seconds: float, seed: int) -> tuple[np.ndarray, float | None]:
    targets = load_targets("treadmill")
    _, log = walk("AB1", "treadmill", seconds, seed, impedance=ImpedanceSet.from_array(impedance))
    P, D, _ = average_features(log.strides[2:])
    return targets.errors(P, D), log.fell_at


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--phase", type=int, default=2, help="0 STF, 1 STE, 2 SWF, 3 SWE")
    parser.add_argument("--seconds", type=float, default=14.0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    base, _ = features(REFERENCE_IMPEDANCE, args.seconds, args.seed)
    print(f"default: peak errors {np.round(base[:, 0], 1)} deg, duration errors "
          f"{np.round(100 * base[:, 1], 1)} %")
    for j, steps in STEPS.items():
        for step in steps:
            impedance = REFERENCE_IMPEDANCE.copy()
            impedance[args.phase, j] += step
            if impedance[args.phase, j] < 0:
                continue
            errors, fell = features(impedance, args.seconds, args.seed)
            value = impedance[args.phase, j]
            if fell is not None:
                print(f"{NAMES[j]} = {value:.3g}: fell at {fell:.1f} s")
                continue
            print(f"{NAMES[j]} = {value:.3g}: peak errors {np.round(errors[:, 0], 1)} deg "
                  f"(change {np.round(errors[:, 0] - base[:, 0], 1)}), duration errors "
                  f"{np.round(100 * errors[:, 1], 1)} %")


if __name__ == "__main__":
    main()
