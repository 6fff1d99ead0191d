"""Seeded linear-quadratic systems with a box-constrained optimum, to check PICE against.

A system is x' = A x + B u + w on 2 states and 3 actions, u in [-1, 1]^3, with
the stage cost g = x' R_s x + u' R_a u of the seed and discount alpha. Its
data set is exploratory: x uniform in the state box [-s, s]^2, u uniform in
the action box, w Gaussian. The reference is computed with the true model,
independently of PICE: the noise-free discounted cost of the box-constrained
optimum from a fixed set of initial states, by long-horizon model-predictive
control (one box-constrained QP in the whole action sequence, solved by OSQP).
A policy is scored by its own noise-free closed-loop cost from the same states
over the same horizon; both add the unconstrained LQR value of the last state,
discounted by alpha^horizon (about 2e-4), so the ratio is >= 1 up to solver
tolerance.

The family spans what the seed's phases can look like: spectral radius
0.5-1.05, process noise 0-5 % of the state box, 15-135 samples, R_a at the
seed's 1e-5 I and at 1e-2 I, and the box active (the unconstrained LQR action
leaves [-1, 1] on many next states) or inactive (the state box is shrunk until
the LQR action stays within +-0.7 on every data and closed-loop state, so the
optimum is the discounted LQR gain itself).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.linalg as sla
import scipy.sparse as sp
from numpy.typing import NDArray

from pice_tuner.pice import GreedyPolicy, OnlinePice, PiceConfig, stage_cost
from pice_tuner.samples import SampleSet

N_X, N_U = 2, 3
R_A_LEVELS = (1e-5, 1e-2)
SAMPLE_COUNTS = (15, 45, 135)
NOISE_LEVELS = (0.0, 0.01, 0.05)  # process-noise SD as a fraction of the state box
HORIZON = 80  # alpha^80 = 2.2e-4 at alpha = 0.9
N_INITIAL = 16


@dataclass(frozen=True, eq=False)
class LqSystem:
    """One seeded system, its data and its box-constrained optimum.

    Attributes
    ----------
    index : int
        Position in the family (also its seed).
    A, B : ndarray, shapes (2, 2), (2, 3)
        True model.
    config : PiceConfig
        PICE parameters (R_a of this system, the rest the seed's).
    noise : float
        Process-noise SD as a fraction of the state box.
    box_active : bool
        Whether the unconstrained LQR action leaves the box on the data.
    state_box : float
        Half-width s of the state box [-s, s]^2.
    samples : SampleSet
        The exploratory data set.
    K_lqr : ndarray, shape (3, 2)
        Unconstrained discounted LQR gain (the optimum when the box is inactive).
    P_lqr : ndarray, shape (2, 2)
        Its value matrix, the terminal cost of both costs.
    x0 : ndarray, shape (N_INITIAL, 2)
        Initial states of the cost comparison.
    optimal_cost : float
        Sum over x0 of the box-constrained optimal discounted cost.
    """

    index: int
    A: NDArray[np.float64]
    B: NDArray[np.float64]
    config: PiceConfig
    noise: float
    box_active: bool
    state_box: float
    samples: SampleSet
    K_lqr: NDArray[np.float64]
    P_lqr: NDArray[np.float64]
    x0: NDArray[np.float64]
    optimal_cost: float

    @property
    def spectral_radius(self) -> float:
        """max |eig(A)|."""
        return float(np.max(np.abs(np.linalg.eigvals(self.A))))

    def closed_loop_cost(self, policy: Callable[[NDArray[np.float64]], NDArray[np.float64]]) -> float:
        """Sum over x0 of the noise-free discounted cost of ``policy`` (batch: (N, 2) -> (N, 3))."""
        return closed_loop_cost(self.A, self.B, self.config, self.P_lqr, self.x0, policy)

    def gain_error(self, policy: GreedyPolicy) -> float:
        """||K - K_lqr||_F / ||K_lqr||_F of the policy's unconstrained gain."""
        return float(np.linalg.norm(policy.gain - self.K_lqr) / np.linalg.norm(self.K_lqr))


def discounted_lqr(
    A: NDArray[np.float64], B: NDArray[np.float64], R_s: NDArray[np.float64],
    R_a: NDArray[np.float64], alpha: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Gain K (3, 2) and value matrix P (2, 2) of the unconstrained discounted LQR.

    The discounted problem is the undiscounted one of (sqrt(alpha) A, sqrt(alpha) B).
    """
    P = sla.solve_discrete_are(np.sqrt(alpha) * A, np.sqrt(alpha) * B, R_s, R_a)
    K = -np.linalg.solve(R_a + alpha * B.T @ P @ B, alpha * B.T @ P @ A)
    return K, P


def closed_loop_cost(
    A: NDArray[np.float64], B: NDArray[np.float64], config: PiceConfig,
    P_terminal: NDArray[np.float64], x0: NDArray[np.float64],
    policy: Callable[[NDArray[np.float64]], NDArray[np.float64]],
) -> float:
    """Sum over ``x0`` (N, 2) of the noise-free discounted cost of ``policy`` on x' = A x + B u.

    HORIZON steps plus alpha^HORIZON x' P_terminal x; inf once |x| leaves 1e6.
    """
    R_s, R_a = config.cost_matrices()
    x = np.array(x0, dtype=float)
    total = 0.0
    for k in range(HORIZON):
        u = policy(x)
        total += config.alpha**k * float(stage_cost(x, u, R_s, R_a).sum())
        x = x @ A.T + u @ B.T
        if not np.isfinite(x).all() or np.abs(x).max() > 1e6:
            return float("inf")
    return total + config.alpha**HORIZON * float(np.einsum("ni,ij,nj->", x, P_terminal, x))


def run_online(system: LqSystem, learner: OnlinePice, steps: int) -> None:
    """Run ``learner`` (online PICE) for ``steps`` transitions of the true ``system``.

    The state starts uniform in the state box [-s, s]^2 and restarts there
    (seeded by the system's index) whenever it leaves it, as the plant's safety
    reset restarts a trial; the process noise is that of the system's data.
    """
    rng = np.random.default_rng([21, system.index])
    s = system.state_box
    x = rng.uniform(-s, s, N_X)
    for _ in range(steps):
        u = learner.act(x)
        x_next = system.A @ x + system.B @ u + s * system.noise * rng.normal(size=N_X)
        learner.record(x, u, x_next)
        x = x_next if np.abs(x_next).max() <= s else rng.uniform(-s, s, N_X)


def fitted_model(samples: SampleSet) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Least-squares linear model x' = A x + B u of a sample set: A (2, 2), B (2, 3)."""
    theta = np.linalg.lstsq(np.hstack([samples.x, samples.u]), samples.x_next, rcond=None)[0]
    return theta[:N_X].T, theta[N_X:].T


def optimal_cost(A, B, config: PiceConfig, P_terminal, x0) -> float:
    """Sum over ``x0`` of min sum_k alpha^k g(x_k, u_k) + alpha^N x_N' P x_N over u_k in the box.

    Condensed MPC: x_k = A^k x_0 + sum_j A^(k-1-j) B u_j, one QP in the N * 3
    actions per initial state (only its linear term changes), solved by OSQP.
    """
    alpha, N = config.alpha, HORIZON
    R_s, R_a = config.cost_matrices()
    powers = [np.linalg.matrix_power(A, k) for k in range(N + 1)]
    Phi = np.vstack(powers[1:])  # x_1..x_N from x_0: (2N, 2)
    Gamma = np.zeros((N_X * N, N_U * N))
    for k in range(1, N + 1):
        for j in range(k):
            Gamma[N_X * (k - 1):N_X * k, N_U * j:N_U * (j + 1)] = powers[k - 1 - j] @ B
    weights = [alpha**k * (R_s if k < N else P_terminal) for k in range(1, N + 1)]
    Qbar = sla.block_diag(*weights)
    Rbar = sla.block_diag(*[alpha**k * R_a for k in range(N)])
    P = 2.0 * (Gamma.T @ Qbar @ Gamma + Rbar)
    P = 0.5 * (P + P.T)
    cross = 2.0 * Gamma.T @ Qbar @ Phi  # q = cross @ x0
    solver = osqp.OSQP(algebra="builtin")
    solver.setup(P=sp.csc_matrix(np.triu(P)), q=cross @ x0[0], A=sp.identity(N_U * N, format="csc"),
                 l=-np.ones(N_U * N), u=np.ones(N_U * N), verbose=False, polishing=False,
                 eps_abs=1e-10, eps_rel=1e-10, max_iter=200000)
    total = 0.0
    for x in x0:
        solver.update(q=cross @ x)
        U = np.clip(solver.solve(raise_error=False).x, -1.0, 1.0)
        X = Phi @ x + Gamma @ U
        total += float(x @ R_s @ x + X @ Qbar @ X + U @ Rbar @ U)
    return total


def make_system(index: int) -> LqSystem:
    """System number ``index`` of the family (factors cycle, the draw is seeded by index)."""
    rng = np.random.default_rng([20, index])
    box_active = index % 2 == 0
    r_a = R_A_LEVELS[(index // 2) % 2]
    n = SAMPLE_COUNTS[(index // 4) % 3]
    noise = NOISE_LEVELS[(index // 12) % 3]
    config = PiceConfig(r_a_diag=(r_a,) * N_U)
    R_s, R_a = config.cost_matrices()
    A = rng.normal(size=(N_X, N_X))
    A *= rng.uniform(0.5, 1.05) / np.max(np.abs(np.linalg.eigvals(A)))
    B = rng.uniform(0.1, 0.5) * rng.normal(size=(N_X, N_U))
    K, P = discounted_lqr(A, B, R_s, R_a, config.alpha)
    x = rng.uniform(-1.0, 1.0, (n, N_X))
    u = rng.uniform(-1.0, 1.0, (n, N_U))
    w = noise * rng.normal(size=(n, N_X))
    x0 = rng.uniform(-1.0, 1.0, (N_INITIAL, N_X))
    s = 1.0
    if not box_active:
        # Scale states, actions and noise together (the data stay a linear system's) until
        # the LQR action is within +-0.7 on every next state and LQR trajectory from x0.
        closed = A + B @ K
        trajectories = np.vstack([x0 @ np.linalg.matrix_power(closed, k).T for k in range(HORIZON)])
        x_next = x @ A.T + u @ B.T + w
        s = min(1.0, 0.7 / np.abs(np.vstack([x_next, trajectories]) @ K.T).max())
        x, u, w, x0 = s * x, s * u, s * w, s * x0
    x_next = x @ A.T + u @ B.T + w
    g = stage_cost(x, u, R_s, R_a)
    samples = SampleSet(np.zeros(n, np.int8), x, u, g, x_next, meta={"subject": f"LQ{index}"})
    return LqSystem(index, A, B, config, noise, box_active, s, samples, K, P, x0,
                    optimal_cost(A, B, config, P, x0))
