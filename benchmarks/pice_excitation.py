"""Whether online data identify the Q-function: the rank of the LSTD features per phase, per preset.

Policy evaluation fits the 15 weights of H (5 x 5 symmetric) to features
quadratic in z = [x; u]. With u = pi(x), the seed's behaviour, the action is a
function of the state, and a batch may not span the 15 features however many
samples it has; exploration noise breaks that dependence. This runs one short
tuning trial on the plant (AB1 treadmill, FSM with Dempster-Shafer detection,
random initial policies, the controller's default impedance) per preset and
prints, per phase, the numerical rank (singular values above 1e-9 of the
largest) of the feature matrix, and in brackets its condition number over that
rank, for the first batch of 15 samples and for all samples of the trial.

Run: .venv/bin/python benchmarks/pice_excitation.py [--updates 35] [--seed 0]
"""

from __future__ import annotations

import argparse

import numpy as np
from knee_fsm_ic.impedance import PHASE_NAMES
from knee_fsm_ic.settings import load_controller_config
from kneesim.sim.tuning import run_trial
from pice_tuner.config import PRESETS, load_tuner_config
from pice_tuner.policy_bank import PolicyBank
from pice_tuner.qfunction import quadratic_features

BATCH = 15


def rank_and_condition(samples) -> str:
    """Numerical rank of the feature matrix, and its condition number over that rank."""
    if len(samples) == 0:
        return "-"
    sv = np.linalg.svd(quadratic_features(np.hstack([samples.x, samples.u])), compute_uv=False)
    kept = sv[sv > 1e-9 * sv[0]]
    return f"{kept.size:2d} ({kept[0] / kept[-1]:.0e})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=35)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    initial = load_controller_config().impedance.to_set().as_array()
    print(f"rank (condition) of the 15 features, full rank 15, {args.updates} updates, "
          f"seed {args.seed}")
    for preset in PRESETS:
        config = load_tuner_config(preset=preset)
        trial = run_trial("AB1", "treadmill", args.seed, PolicyBank(config, seed=args.seed),
                          initial, max_updates=args.updates, detector="ds", config=config)
        data = trial.samples()
        cells = []
        for p, name in enumerate(PHASE_NAMES):
            phase = data.for_phase(p)
            first = phase.select(np.arange(min(BATCH, len(phase))))
            cells.append(f"{name} {rank_and_condition(first)} / {rank_and_condition(phase)} "
                         f"of {len(phase)}")
        print(f"{preset:>10} (exploration SD {config.online.exploration_sd:g}): "
              f"first batch / all  " + "  ".join(cells))


if __name__ == "__main__":
    main()
