"""Which feature errors can any impedance reach on a subject? A CMA-ES search over all twelve.

Reachability (issue 2, test 3) asks whether some impedance set puts the
features in the target set; the tuner (issue 4) can only succeed where one
exists. This searches the twelve parameters with CMA-ES (the ``cma`` package)
and walks every candidate with the same code a tuning trial runs
(:func:`kneesim.sim.tuning.check_feasible`: plant, controller, feature tracker).

Objective, on the features averaged over ``--strides`` strides: the largest
error in units of its tolerance (1.5 deg for peaks, 0.03 of the cycle for
durations), plus a tenth of the mean, so that the search keeps improving the
other features while it pushes the worst one in; a fall or too few valid
strides costs 100. All eight errors are inside the target set when the largest
is below 1. The best set is walked again on another plant seed and printed as
a block for ``knee_fsm_ic/config/controller.yaml``.

Run: .venv/bin/python benchmarks/impedance_search.py [--detector ds] [--generations 15]
(about 10 minutes on two cores with the defaults).
"""

from __future__ import annotations

import argparse
import multiprocessing

import cma
import numpy as np
from knee_fsm_ic.factory import CONTROLLERS
from knee_fsm_ic.settings import load_controller_config
from kneesim.sim.tuning import check_feasible
from pice_tuner.config import load_tuner_config

PHASES = ("stf", "ste", "swf", "swe")
# Search coordinates are offsets from the start in these units, per [K Nm/deg, theta_e deg,
# C Nms/deg] and phase: about the spread of the random initial impedances.
UNIT = np.array([[1.0, 3.0, 0.02], [0.3, 5.0, 0.01], [0.3, 5.0, 0.01], [0.3, 3.0, 0.02]])
FAILED = 100.0


def search_bounds() -> tuple[np.ndarray, np.ndarray]:
    """The controller's admissible impedance, (4, 3) low and high."""
    bounds = load_controller_config().impedance_bounds
    low = [bounds.stiffness_nm_per_deg[0], bounds.equilibrium_deg[0], bounds.damping_nms_per_deg[0]]
    high = [bounds.stiffness_nm_per_deg[1], bounds.equilibrium_deg[1], bounds.damping_nms_per_deg[1]]
    return np.tile(low, (4, 1)), np.tile(high, (4, 1))


class Objective:
    """Picklable objective for the worker pool: coordinates -> (cost, errors)."""

    def __init__(self, args: argparse.Namespace, start: np.ndarray) -> None:
        self.args, self.start = args, start
        self.low, self.high = search_bounds()
        loop = load_tuner_config().loop
        self.tolerance = np.array([loop.tolerance_peak_deg, loop.tolerance_duration_fraction])

    def impedance(self, z: np.ndarray) -> np.ndarray:
        return np.clip(self.start + UNIT * np.reshape(z, (4, 3)), self.low, self.high)

    def evaluate(self, impedance: np.ndarray, seed: int, strides: int) -> tuple[float, np.ndarray]:
        check = check_feasible(self.args.subject, self.args.task, impedance, seed=seed,
                               detector=self.args.detector, strides=strides, margin=10.0)
        errors = check.errors
        # With the safety margin this wide, every refusal is a fall or too few valid strides.
        if check.reason is not None or not np.all(np.isfinite(errors)):
            return FAILED, errors
        scaled = np.abs(errors) / self.tolerance
        return float(scaled.max() + 0.1 * scaled.mean()), errors

    def __call__(self, z: np.ndarray) -> tuple[float, np.ndarray]:
        return self.evaluate(self.impedance(z), self.args.seed, self.args.strides)


def describe(errors: np.ndarray) -> str:
    return (f"peak errors {np.array2string(errors[:, 0], precision=1, sign='+')} deg, "
            f"duration errors {np.array2string(100 * errors[:, 1], precision=1, sign='+')} %")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--subject", default="AB1")
    parser.add_argument("--task", default="treadmill")
    parser.add_argument("--detector", default="ds", choices=CONTROLLERS)
    parser.add_argument("--generations", type=int, default=15)
    parser.add_argument("--popsize", type=int, default=8)
    parser.add_argument("--sigma", type=float, default=0.5, help="initial step, in UNIT")
    parser.add_argument("--strides", type=int, default=10, help="judged strides per candidate")
    parser.add_argument("--seed", type=int, default=0, help="plant seed of the search")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--start", type=float, nargs=12, metavar="X",
                        help="start impedance, K theta_e C per phase STF..SWE (default: controller.yaml)")
    args = parser.parse_args()

    if args.start is None:
        start = load_controller_config().impedance.to_set().as_array()
    else:
        start = np.reshape(args.start, (4, 3))
    objective = Objective(args, start)
    cost, errors = objective.evaluate(start, args.seed, args.strides)
    print(f"start: cost {cost:.3f}; {describe(errors)}", flush=True)
    best = (cost, start, errors)
    es = cma.CMAEvolutionStrategy(np.zeros(12), args.sigma,
                                  {"popsize": args.popsize, "seed": args.seed + 1, "verbose": -9})
    with multiprocessing.Pool(args.workers) as pool:
        for generation in range(args.generations):
            candidates = es.ask()
            results = pool.map(objective, candidates)
            es.tell(candidates, [c for c, _ in results])
            for z, (c, e) in zip(candidates, results, strict=True):
                if c < best[0]:
                    best = (c, objective.impedance(z), e)
            print(f"generation {generation + 1}: best cost {best[0]:.3f}; {describe(best[2])}",
                  flush=True)

    cost, impedance, errors = best
    check_seed = args.seed + 100
    cost_check, errors_check = objective.evaluate(impedance, check_seed, 2 * args.strides)
    inside = "all eight inside" if cost_check < 1.0 else "not all inside"
    print(f"\nbest on seed {check_seed}, {2 * args.strides} strides: cost {cost_check:.3f} "
          f"({inside} the target set); {describe(errors_check)}")
    print("impedance:")
    for name, (K, theta, C) in zip(PHASES, impedance, strict=True):
        print(f"  {name}: {{stiffness_nm_per_deg: {K:.3g}, equilibrium_deg: {theta:.3g}, "
              f"damping_nms_per_deg: {C:.3g}}}")


if __name__ == "__main__":
    main()
