"""Wall time of offline PICE (Algorithm 1) for four FSM phases x 105 samples.

The seed trained each subject's four phase policies offline on 105 samples;
the brief for this package puts that at about 10 s and asks for < 0.1 s for all
four phases together. Two synthetic data sets, four phases each (one random
phase model per phase, seeded):

- "linear": x' = A x + B u + noise with a weak actuator, so the greedy actions
  stay inside the box and every evaluation is a plain LSTD solve (the LQ check of
  the tests, with R_a = 0.01 I);
- "saturating": x' = x + B u + noise (errors persist until the impedance changes)
  with the default R_a = 1e-5 I, where greedy actions saturate, the LSTD
  solutions are indefinite and every evaluation needs the constrained solver.

A third data set, "plant", is 105 samples per phase collected on AB1 treadmill
(``--samples FILE`` from ``kneesim collect``, or collected here with
``kneesim.sim.tuning.collect_samples``), the seed's "105 samples, all four phases".
``--trial`` also times one full tuning trial (135 updates, random policies,
ground-truth phases) in the fast in-process path.

Run: .venv/bin/python benchmarks/pice_offline.py [--repeats N] [--samples FILE] [--trial]
     [--targets FILE]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from pice_tuner.pice import PiceConfig, stage_cost, train_offline
from pice_tuner.samples import SampleSet

SEED_SECONDS = 10.0  # the brief's figure for the seed's offline training
N_SAMPLES = 105
N_PHASES = 4


def linear_phase(phase: int, config: PiceConfig) -> SampleSet:
    rng = np.random.default_rng([1, phase])
    A = rng.normal(size=(2, 2))
    A *= 0.6 / np.max(np.abs(np.linalg.eigvals(A)))
    B = 0.03 * rng.normal(size=(2, 3))
    x = rng.uniform(-0.1, 0.1, (N_SAMPLES, 2))
    u = rng.uniform(-1.0, 1.0, (N_SAMPLES, 3))
    x_next = x @ A.T + u @ B.T + 1e-3 * rng.normal(size=(N_SAMPLES, 2))
    return _sample_set(phase, x, u, x_next, config)


def saturating_phase(phase: int, config: PiceConfig) -> SampleSet:
    rng = np.random.default_rng([2, phase])
    B = 0.15 * rng.normal(size=(2, 3))
    x = rng.uniform(-1.0, 1.0, (N_SAMPLES, 2))
    u = rng.uniform(-1.0, 1.0, (N_SAMPLES, 3))
    x_next = x + u @ B.T + rng.normal(size=(N_SAMPLES, 2)) * [0.1, 0.04]
    return _sample_set(phase, x, u, x_next, config)


def _sample_set(phase, x, u, x_next, config) -> SampleSet:
    g = stage_cost(x, u, *config.cost_matrices())
    return SampleSet(np.full(len(g), phase, np.int8), x, u, g, x_next)


def run(name: str, make_phase, config: PiceConfig, repeats: int) -> None:
    phases = [make_phase(p, config) for p in range(N_PHASES)]
    train_offline(phases[0], config=config)  # warm-up: imports, caches
    totals = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        results = [train_offline(samples, config=config) for samples in phases]
        totals.append(time.perf_counter() - t0)
    total = statistics.median(totals)
    iterations = [r.iterations for r in results]
    per_iteration = total / sum(iterations)
    methods = sorted({info.method for r in results for info in r.infos})
    print(f"{name:>10}: 4 phases x {N_SAMPLES} samples in {total * 1e3:7.1f} ms "
          f"(median of {repeats}), {SEED_SECONDS / total:,.0f}x faster than ~{SEED_SECONDS:g} s")
    print(f"{'':>10}  iterations per phase {iterations}, converged "
          f"{[bool(r.converged) for r in results]}, {per_iteration * 1e3:.2f} ms per "
          f"iteration, evaluation methods {methods}")


def plant_phases(path: str | None, targets: str | None) -> list[SampleSet]:
    """105 samples per phase from AB1 treadmill (a file, or collected now)."""
    if path is not None:
        data = SampleSet.load(path)
    else:
        from kneesim.sim.tuning import collect_samples

        t0 = time.perf_counter()
        data, trials = collect_samples("AB1", "treadmill", N_SAMPLES, targets_path=targets)
        print(f"{'plant':>10}: collected {len(data)} samples in {len(trials)} trials, "
              f"{time.perf_counter() - t0:.0f} s wall")
    phases = [data.for_phase(p) for p in range(N_PHASES)]
    short = [len(p) for p in phases if len(p) < N_SAMPLES]
    if short:
        raise SystemExit(f"plant data has fewer than {N_SAMPLES} samples in a phase: {short}")
    return [p.select(np.arange(N_SAMPLES)) for p in phases]


def time_trial(targets: str | None) -> None:
    """Wall time of one full trial (135 updates unless it succeeds or falls first)."""
    from knee_fsm_ic.factory import REFERENCE_IMPEDANCE
    from knee_fsm_ic.features import load_targets
    from kneesim.sim.tuning import run_trial
    from pice_tuner.config import load_tuner_config
    from pice_tuner.policy_bank import PolicyBank

    config = load_tuner_config()
    trial = run_trial("AB1", "treadmill", 0, PolicyBank(config, seed=0), REFERENCE_IMPEDANCE,
                      detector="reference", config=config,
                      targets=load_targets("treadmill", targets))
    print(f"{'trial':>10}: {trial.n_updates} updates, {trial.sim_time_s:.0f} s simulated in "
          f"{trial.wall_time_s:.1f} s wall ({trial.sim_time_s / trial.wall_time_s:.1f}x real "
          f"time, {1e3 * trial.wall_time_s / max(trial.n_updates, 1):.0f} ms per update)"
          + (f", fell at {trial.fell_at:.0f} s" if trial.fell_at is not None else ""))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--samples", default=None, help="plant sample file (kneesim collect)")
    parser.add_argument("--plant", action="store_true", help="also the plant data set")
    parser.add_argument("--trial", action="store_true", help="also time one full trial")
    parser.add_argument("--targets", default=None, help="targets YAML for collecting/trial")
    args = parser.parse_args()
    run("linear", linear_phase, PiceConfig(r_a_diag=(0.01, 0.01, 0.01)), args.repeats)
    run("saturating", saturating_phase, PiceConfig(), args.repeats)
    if args.plant or args.samples:
        phases = plant_phases(args.samples, args.targets)
        run("plant", lambda p, config: phases[p], PiceConfig(), args.repeats)
    if args.trial:
        time_trial(args.targets)


if __name__ == "__main__":
    main()
