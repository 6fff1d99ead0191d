"""Why the gain goal of issue 20 is not met with process noise: the basis, or the data?

On the box-inactive systems of :mod:`pice_tuner.lq_check` with process noise,
the true Q-function of a linear policy is z' H z + c, where the constant c =
alpha / (1 - alpha) tr(P Sigma_w) is the noise's cost; PICE's quadratic basis
has no constant. This script separates the two possible causes of a gain error:

- shipped: the calibrated preset's offline PICE on the system's own data
  (15-135 samples);
- quad / quad+1: exact policy iteration with unconstrained LSTD-Q (the box is
  inactive, so the greedy policy is linear) on the same data, without and with a
  constant feature;
- the same, with a constant, on 1e3, 1e4 and 1e5 fresh samples of the same
  system (x, u uniform in its boxes, the same noise), and without it on 1e5.

If the missing constant were the cause, quad+1 would reach the LQR gain as the
data grow and quad would not. Gain error is ||K - K_lqr||_F / ||K_lqr||_F.

Run: .venv/bin/python benchmarks/pice_noise_gain.py [indices ...]
(default: the noisy box-inactive systems 13-35 of benchmarks/pice_lqr.py)
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np
from numpy.typing import NDArray
from pice_tuner.config import load_tuner_config
from pice_tuner.lq_check import make_system
from pice_tuner.pice import stage_cost, train_offline

N_Z = 5  # 2 states + 3 actions
DEFAULT_SYSTEMS = (13, 15, 17, 19, 21, 23, 25, 27, 29, 31, 33, 35)


def features(z: NDArray[np.float64], constant: bool) -> NDArray[np.float64]:
    """Quadratic monomials z_i z_j (i <= j) of z (N, 5), and a constant column if asked."""
    i, j = np.triu_indices(N_Z)
    quadratic = z[:, i] * z[:, j]
    return np.hstack([quadratic, np.ones((len(z), 1))]) if constant else quadratic


def lstd_policy_iteration(x, u, g, x_next, alpha: float, constant: bool, iterations: int = 30):
    """Gain K (3, 2) of exact policy iteration with unconstrained LSTD-Q, from K = 0."""
    K = np.zeros((3, 2))
    phi = features(np.hstack([x, u]), constant)
    i, j = np.triu_indices(N_Z)
    for _ in range(iterations):
        phi_next = features(np.hstack([x_next, x_next @ K.T]), constant)
        w = np.linalg.lstsq(phi.T @ (phi - alpha * phi_next), phi.T @ g, rcond=None)[0]
        H = np.zeros((N_Z, N_Z))
        H[i, j] = w[: i.size]
        H = 0.5 * (H + H.T)  # off-diagonal monomials carry 2 H_ij
        K_next = -np.linalg.solve(H[2:, 2:], H[2:, :2])
        if np.linalg.norm(K_next - K) < 1e-13:
            break
        K = K_next
    return K_next


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("systems", type=int, nargs="*", default=list(DEFAULT_SYSTEMS))
    args = parser.parse_args()
    calibrated = load_tuner_config(preset="calibrated").pice_config()
    rng = np.random.default_rng(0)
    columns = ["shipped", "quad", "quad+1", "+1 1e3", "+1 1e4", "+1 1e5", "quad 1e5"]
    print(f"{'system':>6} {'noise':>5} {'R_a':>6} {'n':>4} " + " ".join(f"{c:>9}" for c in columns))
    rows = []
    for index in args.systems:
        lq = make_system(index)
        if lq.box_active or lq.noise == 0.0:
            raise SystemExit(f"system {index} is not a noisy box-inactive system")
        config = dataclasses.replace(calibrated, r_a_diag=lq.config.r_a_diag)
        R_s, R_a = config.cost_matrices()

        def error(K: NDArray[np.float64], lq=lq) -> float:
            return float(np.linalg.norm(K - lq.K_lqr) / np.linalg.norm(lq.K_lqr))

        d = lq.samples
        row = [lq.gain_error(train_offline(d, config=config).policy),
               error(lstd_policy_iteration(d.x, d.u, d.g, d.x_next, config.alpha, False)),
               error(lstd_policy_iteration(d.x, d.u, d.g, d.x_next, config.alpha, True))]
        s = lq.state_box
        for n in (1_000, 10_000, 100_000):
            x, u = rng.uniform(-s, s, (n, 2)), rng.uniform(-s, s, (n, 3))
            x_next = x @ lq.A.T + u @ lq.B.T + s * lq.noise * rng.normal(size=(n, 2))
            g = stage_cost(x, u, R_s, R_a)
            row.append(error(lstd_policy_iteration(x, u, g, x_next, config.alpha, True)))
        row.append(error(lstd_policy_iteration(x, u, g, x_next, config.alpha, False)))
        rows.append(row)
        print(f"{index:6d} {lq.noise:5.2f} {lq.config.r_a_diag[0]:6.0e} {len(d):4d} "
              + " ".join(f"{v:9.2e}" for v in row), flush=True)
    table = np.array(rows)
    for label, reduce in (("median", np.median), ("max", np.max)):
        print(f"{label:>23} " + " ".join(f"{v:9.2e}" for v in reduce(table, axis=0)))


if __name__ == "__main__":
    main()
