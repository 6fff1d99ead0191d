"""Issue 23: PICE tuning over a sampled virtual population, per kind of subject.

Samples ``--n`` subjects of each kind (``kneesim subjects sample``, population
seed ``--seed``) into ``--out/subjects``, then runs ``kneesim experiment
population`` on that folder once per tuner preset (the seed's method and the
calibrated one, side by side): both tasks, the seed's random start and a random
start around each subject's own target-free start, from each start random and
pre-trained initial policies (pre-trained on the shipped subject of the same kind,
AB1 or TF1, on the same task), online PICE up to the update cap. Prints, per
preset, kind, start and policy, the success rate, updates to success (median,
range), resets, falls and end reasons, and whether pre-training needs fewer
updates; exits 0 when every row reaches the issue's goal (success on >= 80 %
within the cap; pre-trained fewer updates than random).

This measures generalisation: the method is calibrated on the shipped subjects
and reported here on sampled ones; do not tune it to this benchmark.

Run: .venv/bin/python benchmarks/pice_population.py [--n 20] [--seed 0] [--workers 2]
     [--trials 1] [--preset seed calibrated] [--quick]   # --quick: 3 updates per trial,
     numbers meaningless. The full size is 640 trials (20 + 20 subjects, both tasks, two
     starts, two policies, two presets), each up to a minute of one core: hours.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from gait_sim.population import sample_subjects, write_subjects
from kneesim.experiments.suite import run_experiment
from pice_tuner.config import PRESETS


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=20, help="subjects per kind (ab, tf)")
    parser.add_argument("--seed", type=int, default=0, help="population seed (also the experiment's)")
    parser.add_argument("--trials", type=int, default=1, help="trials per subject, task and start")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--preset", nargs="+", choices=list(PRESETS), default=list(PRESETS),
                        help="tuner presets, each a full run")
    parser.add_argument("--quick", action="store_true", help="CI budget: 3 updates per trial")
    parser.add_argument("--out", default="out/pice_population")
    args = parser.parse_args()
    out = Path(args.out)
    folder = out / "subjects"
    for kind in ("ab", "tf"):
        write_subjects(sample_subjects(args.n, args.seed, kind), folder)
    print(f"{2 * args.n} subjects ({args.n} ab, {args.n} tf, seed {args.seed}) -> {folder}", flush=True)
    met = True
    for preset in args.preset:
        outcome = run_experiment("population", out / "experiment" / preset, trials=args.trials,
                                 workers=args.workers, seed=args.seed, quick=args.quick, subjects=str(folder),
                                 preset=preset)
        print(f"\n{preset} preset:")
        for comparison in outcome.comparisons:
            print(f"  {comparison.quantity}: {comparison.ours}  "
                  f"[{'meets' if comparison.matched else 'misses'} {comparison.criterion}]")
        failed = [r for r in outcome.rows if r.get("error")]
        if failed:
            print(f"  {len(failed)} of {len(outcome.rows)} trials did not start: e.g. {failed[0]['error']}")
        print(f"  report: {out / 'experiment' / preset / 'report.md'}")
        met &= bool(outcome.comparisons) and all(c.matched for c in outcome.comparisons)
    return 0 if met else 1

if __name__ == "__main__":
    sys.exit(main())
