"""Offline PICE (the seed's Algorithm 1): policy iteration on a fixed sample set of one phase.

Each iteration evaluates the current greedy policy (:func:`pice_tuner.solvers.evaluate_policy`)
and improves it (:func:`pice_tuner.solvers.make_policy`), until successive Q
matrices are within eps_a, the iteration cap, or a revisited iterate (a cycle),
which ends in its member of lowest estimated cost (:func:`estimated_cost`,
:func:`model_cost`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pice_tuner.qfunction import matrix_to_weights
from pice_tuner.samples import SampleSet
from pice_tuner.solvers import (
    EvaluationInfo,
    GreedyPolicy,
    PiceConfig,
    evaluate_policy,
    initial_matrix,
    make_policy,
    stage_cost,
)


@dataclass(frozen=True)
class OfflineResult:
    """Outcome of :func:`train_offline`.

    Attributes
    ----------
    H : ndarray, shape (n, n)
        Final Q-function matrix (PSD, inside the ball).
    policy : GreedyPolicy
        Greedy policy of ``H``, the policy the phase deploys.
    distances : ndarray, shape (iterations,)
        ||r_i - r_(i-1)||_2 (= ||H_i - H_(i-1)||_F) per policy iteration.
    iteration_times : ndarray, shape (iterations,)
        Wall time of each iteration [s]: one evaluation, which includes the
        improvement step, i.e. solving the current greedy policy's box QPs at
        all next states (the policy object itself is set up lazily).
    infos : list of EvaluationInfo
        One per iteration.
    converged : bool
        Whether the last distance is <= eps_a.
    n_dropped : int
        Non-finite samples removed before training.
    qp_fallbacks : int
        Greedy actions that fell back to the clipped linear action.
    estimated_costs : ndarray, shape (iterations,)
        :func:`estimated_cost` of the policy each iteration evaluated, on the
        data's states.
    cycle : tuple of int
        Iterations whose policies formed the cycle that stopped training (empty
        if none did); ``H`` is the one of them with the lowest estimated cost.
    """

    H: NDArray[np.float64]
    policy: GreedyPolicy
    distances: NDArray[np.float64]
    iteration_times: NDArray[np.float64]
    infos: list[EvaluationInfo]
    converged: bool
    n_dropped: int
    qp_fallbacks: int
    estimated_costs: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    cycle: tuple[int, ...] = ()

    @property
    def iterations(self) -> int:
        """Number of policy iterations run."""
        return int(self.distances.size)

    @property
    def ended(self) -> bool:
        """Whether training converged or resolved a cycle (rather than hit the cap)."""
        return self.converged or bool(self.cycle)


def train_offline(
    samples: SampleSet,
    initial_H: ArrayLike | None = None,
    config: PiceConfig | None = None,
) -> OfflineResult:
    """Offline PICE (Algorithm 1) on a fixed sample set of one phase.

    Iteration i evaluates the greedy policy pi_i of H_i; its Q matrix is
    H_(i+1). Training stops when ||r_(i+1) - r_i|| <= eps_a (converged), at
    ``config.max_offline_iterations``, or, with ``cycle_rule="best"``, when
    H_(i+1) revisits an earlier H_j (see :class:`PiceConfig`): the policies
    pi_j, ..., pi_i would then repeat for ever, and the result is the H_k among
    them whose policy has the lowest estimated cost (``cycle_estimate``).
    Select the phase first (:meth:`SampleSet.for_phase`); all given samples
    are used.

    Parameters
    ----------
    samples : SampleSet
        Transitions (x, u, g, x'); non-finite ones are dropped and counted.
    initial_H : array_like, shape (n, n), optional
        r_initial as a matrix; default the identity (policy u = 0; inferred, the
        seed does not give r_initial).
    config : PiceConfig, optional

    Returns
    -------
    OfflineResult
    """
    config = config or PiceConfig()
    clean, n_dropped = samples.filter_valid()
    H = initial_matrix(initial_H, config)
    policy = make_policy(H, config)
    iterates: list[NDArray[np.float64]] = []  # H_0, H_1, ...: H_i's greedy policy is pi_i
    distances: list[float] = []
    costs: list[float] = []
    times: list[float] = []
    infos: list[EvaluationInfo] = []
    cycle: tuple[int, ...] = ()
    fallbacks = 0
    for i in range(config.max_offline_iterations):
        t0 = time.perf_counter()
        iterates.append(H)
        Q, info = evaluate_policy(clean, policy, config, warm_start=matrix_to_weights(H))
        costs.append(estimated_cost(Q, policy, clean.x) if config.cycle_estimate == "q"
                     else model_cost(policy, clean, config))
        fallbacks += policy.fallback_count
        H = Q
        policy = make_policy(H, config)
        times.append(time.perf_counter() - t0)
        distances.append(float(np.linalg.norm(H - iterates[-1])))
        infos.append(info)
        if distances[-1] <= config.eps_a:
            break
        if config.cycle_rule == "best":
            # Near-repeats: the iterates approach a cycle geometrically, and waiting for
            # eps_a costs 10-20 iterations more without changing its members.
            # H_0 is a guess, not the Q of any policy, so it cannot be a member: a first
            # evaluation far from it and a second one back near it is not yet a cycle.
            tolerance = max(config.eps_a, config.cycle_tol * distances[-1])
            repeats = [j for j in range(1, i) if np.linalg.norm(H - iterates[j]) <= tolerance]
            if repeats:
                cycle = tuple(range(repeats[-1], i + 1))
                best = min(cycle, key=lambda k: costs[k])
                H = iterates[best]
                policy = make_policy(H, config)
                break
    return OfflineResult(
        H=H,
        policy=policy,
        distances=np.array(distances),
        iteration_times=np.array(times),
        infos=infos,
        converged=bool(distances) and distances[-1] <= config.eps_a,
        n_dropped=n_dropped,
        qp_fallbacks=fallbacks,
        estimated_costs=np.array(costs),
        cycle=cycle,
    )


def estimated_cost(H_pi: ArrayLike, policy: GreedyPolicy, states: ArrayLike) -> float:
    """Off-policy estimate of a policy's discounted cost: mean of Q_pi(x, pi(x)) over states.

    Parameters
    ----------
    H_pi : array_like, shape (n, n)
        The policy's own evaluated Q matrix (the evaluation of ``policy``, not
        the matrix whose greedy policy it is).
    policy : GreedyPolicy
    states : array_like, shape (N, n_x)
        Start states, e.g. the states of the data set.

    Returns
    -------
    float
        Dimensionless cost, the mean of V_pi = Q_pi(x, pi(x)).
    """
    states = np.asarray(states, dtype=float)
    z = np.hstack([states, policy.batch(states)])
    return float(np.mean(np.einsum("ni,ij,nj->n", z, np.asarray(H_pi, dtype=float), z)))


def model_cost(policy: GreedyPolicy, samples: SampleSet, config: PiceConfig) -> float:
    """Discounted cost of ``policy`` on a linear model fitted to ``samples``, from their states.

    x' = [x, u] Theta by least squares on the samples' transitions; the policy
    then runs on that model, noise-free, from each sample's x for as many
    steps as make alpha^steps <= 1e-3, and the mean discounted stage cost is
    returned (inf if the model's closed loop leaves |x| <= 1e6).
    """
    theta = np.linalg.lstsq(np.hstack([samples.x, samples.u]), samples.x_next, rcond=None)[0]
    R_s, R_a = config.cost_matrices()
    steps = int(np.ceil(np.log(1e-3) / np.log(config.alpha)))
    x = samples.x.copy()
    total = np.zeros(len(x))
    for k in range(steps):
        u = policy.batch(x)
        total += config.alpha**k * stage_cost(x, u, R_s, R_a)
        x = np.hstack([x, u]) @ theta
        if not np.isfinite(x).all() or np.abs(x).max() > 1e6:
            return float("inf")
    return float(total.mean())
