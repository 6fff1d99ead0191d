"""Issue 4 test 4 in full: online PICE from pre-trained vs random initial policies (seed Table I).

Per seed: a random feasible initial impedance (kneesim.sim.tuning), then two trials
on the same plant seed: from policies pre-trained offline on this subject's
collected data (>= 105 samples per phase, trials under random behaviour
policies, seeds 100+), and from random policies. Prints both trials per seed
and the table; exits 0 if both reach success on >= 4 of the seeds and the
pre-trained start needs fewer updates on average.

``--targets`` replaces the packaged targets (knee_fsm_ic/config/targets.yaml),
e.g. with a diagnostic file, to see which target the plant cannot reach.

Run: .venv/bin/python benchmarks/pice_closed_loop.py [--seeds 0 1 2 3 4] [--targets FILE]
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from knee_fsm_ic.factory import CONTROLLERS
from kneesim.sim.tuning import collect_samples, compare_initial_policies, comparison_table
from pice_tuner.config import PRESETS, load_tuner_config
from pice_tuner.policy_bank import PolicyBank
from pice_tuner.samples import SampleSet


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--subject", default="AB1")
    parser.add_argument("--task", default="treadmill")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--targets", default=None, help="targets YAML (default: packaged)")
    parser.add_argument("--detector", default="reference", choices=CONTROLLERS)
    parser.add_argument("--max-updates", type=int, default=135)
    parser.add_argument("--preset", default="seed", choices=list(PRESETS),
                        help="tuner preset (the README's figures: calibrated)")
    parser.add_argument("--offline-samples", type=int, default=105, help="per phase")
    parser.add_argument("--save-data", default=None, help="write the offline samples (.npz)")
    parser.add_argument("--offline-data", default=None,
                        help="pre-train on this samples file (.npz) instead of collecting")
    args = parser.parse_args()
    config = load_tuner_config(preset=args.preset)
    t0 = time.perf_counter()
    if args.offline_data:
        data, source = SampleSet.load(args.offline_data), args.offline_data
    else:
        data, trials = collect_samples(args.subject, args.task, args.offline_samples, seed=100,
                                       detector=args.detector, config=config,
                                       targets_path=args.targets)
        source = f"{len(trials)} trials"
    if args.save_data:
        data.save(args.save_data)
    counts = [len(data.for_phase(p)) for p in range(4)]
    print(f"offline data: {counts} samples per phase from {source} "
          f"({time.perf_counter() - t0:.0f} s wall)", flush=True)
    bank = PolicyBank(config, seed=0, meta={"subject": args.subject, "task": args.task})
    for p, r in enumerate(bank.pretrain(data)):
        print(f"  phase {p}: {r.iterations} offline iterations, converged {r.converged}, "
              f"last distance {r.distances[-1]:.2e}", flush=True)
    rows = compare_initial_policies(args.subject, args.task, args.seeds, bank,
                                    max_updates=args.max_updates, detector=args.detector,
                                    config=config, targets_path=args.targets,
                                    progress=lambda line: print(line, flush=True))
    print(comparison_table(rows))
    pre = [r.pretrained for r in rows]
    rnd = [r.random for r in rows]
    walls = [t.wall_time_s for t in pre + rnd]
    print(f"success: pre-trained {sum(t.success for t in pre)}/{len(rows)}, random "
          f"{sum(t.success for t in rnd)}/{len(rows)}; mean updates pre-trained "
          f"{np.mean([t.n_updates for t in pre]):.1f}, random {np.mean([t.n_updates for t in rnd]):.1f}; "
          f"trial wall time {np.mean(walls):.0f} s mean, {np.max(walls):.0f} s max; "
          f"total {time.perf_counter() - t0:.0f} s")
    need = -(-4 * len(rows) // 5)
    ok = (sum(t.success for t in pre) >= need and sum(t.success for t in rnd) >= need
          and np.mean([t.n_updates for t in pre]) < np.mean([t.n_updates for t in rnd]))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
