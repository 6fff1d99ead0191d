"""How well can online batches see the action's effect? Plant finite differences against feature noise.

Issue 4: random-start tuning trials fail with phases whose errors a policy never
learns to correct. This measures, per phase, the effect of one unit of
normalised action on the next scaled state (the B of x' = A x + B u), on the
plant itself, and sets it against the spread of the state that one update sees:

- B by central differences: the controller's default impedance with one
  parameter moved by +-``--units`` unit actions (``action_step`` of tuner.yaml),
  ``--seconds`` of walking each, the same plant seed on both sides (common
  random numbers), divided by the width in unit actions;
- the SD of 4-stride window means of each scaled feature at the default
  impedance: the noise on x' in one update;
- optionally, for ``SAMPLES`` files written by ``kneesim tune --out``: the least
  squares fit x' ~ [x, u, 1] per phase and the standard error of its u
  columns. The effect is identifiable from those samples where |B| is well
  above that error.

benchmarks/pice_plant_sensitivity.py prints the raw feature errors at a few
large steps of one phase; this one puts the tuner's unit action next to the
noise an update sees, for every phase and action.

Run: .venv/bin/python benchmarks/pice_identifiability.py [--units 10] [--seconds 60] [SAMPLES ...]
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
from knee_fsm_ic.impedance import ImpedanceSet
from knee_fsm_ic.settings import load_controller_config
from kneesim.sim.walk import walk
from pice_tuner.config import load_tuner_config
from pice_tuner.samples import SampleSet

PHASES = ("STF", "STE", "SWF", "SWE")
ACTIONS = ("dK", "dtheta_e", "dC")


def stride_features(impedance: np.ndarray, seconds: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Per valid stride (after the first two): peaks [deg] and durations [fraction], shape (n, 4) each."""
    _, log = walk("AB1", "treadmill", seconds, seed=seed, impedance=ImpedanceSet.from_array(impedance),
                  detector="ds")
    strides = [s for s in log.strides[2:] if s.valid]
    return (np.array([s.peak_angle_deg for s in strides]), np.array([s.duration_fraction for s in strides]))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("samples", nargs="*", help="sample files of tuning trials (kneesim tune --out)")
    parser.add_argument("--units", type=float, default=10.0, help="half-width of the difference [unit actions]")
    parser.add_argument("--seconds", type=float, default=60.0, help="walking per impedance [s]")
    parser.add_argument("--seed", type=int, default=2, help="plant seed, the same for every walk")
    args = parser.parse_args()
    config = load_tuner_config()
    step = config.action_step  # (4 phases, 3 actions)
    scale = np.array([config.scaling.peak_error_deg, config.scaling.duration_error_fraction])
    base = load_controller_config().impedance.to_set().as_array()

    P, D = stride_features(base, args.seconds, args.seed)
    windows = len(P) // 4
    if windows < 2:
        print(f"{args.seconds} s gave {len(P)} valid strides: too few for a window SD; walk longer",
              file=sys.stderr)
        return 2
    window_mean = [F[:4 * windows].reshape(windows, 4, 4).mean(axis=1) for F in (P, D)]
    noise = np.stack([window_mean[k].std(axis=0) / scale[k] for k in range(2)], axis=1)  # (4, 2)
    print(f"{windows} windows of 4 strides at the default impedance; B per unit action in scaled state, "
          f"and |B| / window SD")
    for p, phase in enumerate(PHASES):
        B = np.zeros((2, 3))
        for j in range(3):
            plus, minus = base.copy(), base.copy()
            plus[p, j] += args.units * step[p, j]
            minus[p, j] = max(0.0, minus[p, j] - args.units * step[p, j])  # bounds start at 0
            width = (plus[p, j] - minus[p, j]) / step[p, j]
            (Pp, Dp), (Pm, Dm) = (stride_features(imp, args.seconds, args.seed) for imp in (plus, minus))
            B[:, j] = [(Pp[:, p].mean() - Pm[:, p].mean()) / scale[0] / width,
                       (Dp[:, p].mean() - Dm[:, p].mean()) / scale[1] / width]
        ratio = np.abs(B) / noise[p][:, None]
        for row, name in enumerate(("peak", "duration")):
            cells = "  ".join(f"{a} {B[row, j]:+.4f} ({ratio[row, j]:.2f})" for j, a in enumerate(ACTIONS))
            print(f"{phase} {name:8s} window SD {noise[p, row]:.4f}: {cells}", flush=True)

    for path in args.samples:
        samples = SampleSet.load(path, allow_nonfinite=True)
        for p, phase in enumerate(PHASES):
            q = samples.for_phase(p)
            ok = np.all(np.isfinite(q.x), axis=1) & np.all(np.isfinite(q.x_next), axis=1)
            X = np.hstack([q.x[ok], q.u[ok], np.ones((ok.sum(), 1))])
            coef, *_ = np.linalg.lstsq(X, q.x_next[ok], rcond=None)
            residual_var = (q.x_next[ok] - X @ coef).var(axis=0).mean()
            se = np.sqrt(np.diag(np.linalg.inv(X.T @ X)) * residual_var)[2:5]
            fitted = coef[2:5].T  # (2 states, 3 actions)
            print(f"{path} {phase}: {ok.sum()} samples; fitted B peak {np.round(fitted[0], 4).tolist()}, "
                  f"duration {np.round(fitted[1], 4).tolist()}; SE per action {np.round(se, 4).tolist()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
