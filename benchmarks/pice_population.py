"""Issue 23: PICE tuning over a sampled virtual population, per kind of subject.

Samples ``--n`` subjects of each kind (``kneesim subjects sample``, population
seed ``--seed``) into ``--out/subjects``, then runs ``kneesim experiment
population`` on that folder: both tasks, the seed's random start and a random
start around each subject's own target-free start, random initial policies,
online PICE up to the update cap. Prints, per kind and start, the success rate,
updates to success (median, range), resets, falls and end reasons, and exits 0
when every kind and start reaches the issue's goal (success on >= 80 % within
the cap).

This measures generalisation: the method is calibrated on the shipped subjects
and reported here on sampled ones; do not tune it to this benchmark.

Not yet in it (issue 23, item 4): pre-trained initial policies, and the tuner
presets of the PICE issue (20); both wait for those to land.

Run: .venv/bin/python benchmarks/pice_population.py [--n 20] [--seed 0] [--workers 2]
     [--trials 1] [--quick]   # --quick: 3 updates per trial, numbers meaningless
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from gait_sim.population import sample_subjects, write_subjects
from kneesim.experiments.suite import run_experiment


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=20, help="subjects per kind (ab, tf)")
    parser.add_argument("--seed", type=int, default=0, help="population seed (also the experiment's)")
    parser.add_argument("--trials", type=int, default=1, help="trials per subject, task and start")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--quick", action="store_true", help="CI budget: 3 updates per trial")
    parser.add_argument("--out", default="out/pice_population")
    args = parser.parse_args()
    out = Path(args.out)
    folder = out / "subjects"
    for kind in ("ab", "tf"):
        write_subjects(sample_subjects(args.n, args.seed, kind), folder)
    print(f"{2 * args.n} subjects ({args.n} ab, {args.n} tf, seed {args.seed}) -> {folder}", flush=True)
    outcome = run_experiment("population", out / "experiment", trials=args.trials, workers=args.workers,
                             seed=args.seed, quick=args.quick, subjects=str(folder))
    for comparison in outcome.comparisons:
        print(f"{comparison.quantity}: {comparison.ours}  "
              f"[{'meets' if comparison.matched else 'misses'} {comparison.criterion}]")
    failed = [r for r in outcome.rows if r.get("error")]
    if failed:
        print(f"{len(failed)} of {len(outcome.rows)} trials found no start: e.g. {failed[0]['error']}")
    print(f"report: {out / 'experiment' / 'report.md'}")
    return 0 if outcome.comparisons and all(c.matched for c in outcome.comparisons) else 1


if __name__ == "__main__":
    sys.exit(main())
