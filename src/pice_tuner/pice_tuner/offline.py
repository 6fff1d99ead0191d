"""Offline PICE (the seed's Algorithm 1): policy iteration on a fixed sample set of one phase.

Each iteration evaluates the current greedy policy (:func:`pice_tuner.solvers.evaluate_policy`)
and improves it (:func:`pice_tuner.solvers.make_policy`), until successive Q
matrices are within eps_a, the iteration cap, or a revisited iterate (a cycle),
which ends in its member of lowest estimated cost (:func:`estimated_cost`,
:func:`model_cost`). An option not in the seed (``acceleration="secant"``)
replaces a step of a slow geometric convergence by the limit it is heading for,
kept only if that point's residual is smaller (:func:`_secant_step`). Another
(``final_check="model"``) returns an earlier policy where the data's linear
model rates the last one worse (:func:`_cheaper_on_model`).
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
    project_feasible,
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
    extrapolations, rejected_extrapolations : int
        Secant steps tried (``acceleration="secant"``) and those the safeguard
        refused; each refused one cost an evaluation, counted in ``distances``.
    returned_iterate : int or None
        With ``final_check="model"``, the iteration whose policy (greedy of
        H_k, k = 0 the initial guess) was returned instead of the last, because
        it costs less on the data's linear model; None where the last was kept.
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
    extrapolations: int = 0
    rejected_extrapolations: int = 0
    returned_iterate: int | None = None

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
    With ``acceleration="secant"``, from iteration 2 on (the residual of the
    guess H_0 says nothing about the asymptotic rate), after a plain step
    whose residual shrank along the previous one's direction the next iterate
    is the secant extrapolation (:func:`_secant_step`); if its residual
    ||T(H_e) - H_e|| is not below the plain step's, it is refused (excluded
    from cycles) and training goes on from the plain point. Every evaluation
    counts as an iteration, refused ones included; the returned H is always
    an evaluation (or a cycle's member), never an extrapolation.
    With ``final_check="model"``, the returned policy is then checked against
    every evaluated one on the data's linear model (:func:`_cheaper_on_model`);
    the cheapest replaces it if it is cheaper (H_0 included: training then
    keeps its start).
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
    # Secant acceleration: plain[i] is whether H_i = T(H_(i-1)); `secant_from` the plain
    # point (T(H_i), its greedy policy and its residual) an extrapolated H_(i+1) must beat.
    plain: list[bool] = []
    secant_from: tuple[NDArray[np.float64], GreedyPolicy, float] | None = None
    refused: set[int] = set()  # iterations that evaluated a refused extrapolation
    extrapolations = 0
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
        plain.append(i == 0 or secant_from is None)
        if secant_from is not None:
            fallback, fallback_policy, residual = secant_from
            secant_from = None
            if distances[-1] >= residual:
                # The safeguard: the extrapolated iterate's residual did not drop below the
                # plain step's, so resume from the plain point (the next step is plain).
                refused.add(i)
                H, policy = fallback, fallback_policy
                continue
        if distances[-1] <= config.eps_a:
            break
        if config.cycle_rule == "best":
            # Near-repeats: the iterates approach a cycle geometrically, and waiting for
            # eps_a costs 10-20 iterations more without changing its members.
            # H_0 is a guess, not the Q of any policy, so it cannot be a member: a first
            # evaluation far from it and a second one back near it is not yet a cycle.
            tolerance = max(config.eps_a, config.cycle_tol * distances[-1])
            repeats = [j for j in range(1, i) if np.linalg.norm(H - iterates[j]) <= tolerance
                       and j not in refused]
            if repeats:
                cycle = tuple(k for k in range(repeats[-1], i + 1) if k not in refused)
                best = min(cycle, key=lambda k: costs[k])
                H = iterates[best]
                policy = make_policy(H, config)
                break
        if config.acceleration == "secant" and i >= 2 and plain[i] and i - 1 not in refused:
            extrapolated = _secant_step(iterates[i - 1], iterates[i], H, config)
            if extrapolated is not None:
                extrapolations += 1
                secant_from = (H, policy, distances[-1])
                H = extrapolated
                policy = make_policy(H, config)
    returned_iterate = None
    if config.final_check == "model":
        evaluated = [k for k in range(len(iterates)) if k not in refused]
        returned_iterate = _cheaper_on_model(
            policy, [iterates[k] for k in evaluated],
            [costs[k] for k in evaluated] if config.cycle_estimate == "model" else None, clean, config)
        if returned_iterate is not None:
            returned_iterate = evaluated[returned_iterate]
            H = iterates[returned_iterate]
            policy = make_policy(H, config)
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
        extrapolations=extrapolations,
        rejected_extrapolations=len(refused),
        returned_iterate=returned_iterate,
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


def _cheaper_on_model(
    policy: GreedyPolicy, candidates: list[NDArray[np.float64]], candidate_costs: list[float] | None,
    samples: SampleSet, config: PiceConfig,
) -> int | None:
    """Index of the candidate H whose greedy policy is cheapest on the model, if cheaper than ``policy``.

    Costs are :func:`model_cost` (``candidate_costs`` where training already
    computed them); an infinite one is a closed loop that leaves the model's
    |x| <= 1e6. None where ``policy`` costs no more than every candidate (a tie
    keeps it). No margin: on systems 0-59 of benchmarks/pice_lqr.py, requiring
    the candidate to be 1.05-10x cheaper changed no system, 1.02x two, and
    none (1x) gave the lowest mean cost over the optimum (1.0183, the last
    iterate 1.0197) with the same shares and gain errors.
    """
    if candidate_costs is None:
        candidate_costs = [model_cost(make_policy(H, config), samples, config) for H in candidates]
    if not candidates:
        return None
    best = int(np.argmin(candidate_costs))
    last = model_cost(policy, samples, config)
    return best if last > candidate_costs[best] else None


# Smallest |rho| extrapolated. Exact evaluation makes policy iteration Newton-like where the
# active set is settled (ratios 0.01-0.2); extrapolating those cost an evaluation more on 2 of
# the benchmark's systems 0-59 at 0 and gained nothing (benchmarks/pice_lqr.py).
SECANT_MIN_RATIO = 0.3
SECANT_MAX_RATIO = 0.9  # largest |rho| extrapolated: a step of at most 9 residuals
SECANT_MIN_COSINE = 0.9  # successive residuals this (anti-)aligned count as one geometric tail


def _secant_step(
    H_prev: NDArray[np.float64], H: NDArray[np.float64], TH: NDArray[np.float64], config: PiceConfig,
) -> NDArray[np.float64] | None:
    """The limit of a geometric residual tail, projected onto E; None where there is none.

    With H = T(H_prev), the residuals f_prev = H - H_prev and f = TH - H. If f =
    rho f_prev along one direction (|cosine| >= SECANT_MIN_COSINE, 0 < |rho| <=
    SECANT_MAX_RATIO; rho < 0 is a convergence that alternates about its limit),
    plain iteration would add f (rho + rho^2 + ...) more: return
    TH + rho / (1 - rho) f, the secant (Aitken) extrapolation.
    """
    f_prev, f = H - H_prev, TH - H
    norms = float(np.linalg.norm(f_prev)) * float(np.linalg.norm(f))
    if norms == 0.0:
        return None
    inner = float(np.sum(f * f_prev))
    rho = inner / float(np.sum(f_prev * f_prev))
    if abs(inner) / norms < SECANT_MIN_COSINE or not SECANT_MIN_RATIO <= abs(rho) <= SECANT_MAX_RATIO:
        return None
    return project_feasible(TH + rho / (1.0 - rho) * f, config)
