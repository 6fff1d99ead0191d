"""Policy evaluation and improvement of PICE: the solvers behind one policy iteration.

Li, Wen, Gao, Si, Huang, IEEE T-RO 2022 (the seed), Sections III-IV: the
parameters of one phase's learner (:class:`PiceConfig`), the stage cost
(eq. 5), policy improvement, the greedy box-constrained QP of eq. 19
(:class:`GreedyPolicy`, :func:`make_policy`), and policy evaluation, the sample
projected Bellman equation of eq. 16-22 (:func:`evaluate_policy`: the LSTD-Q
system, then its exact or constrained solution, or the paper's schedule).
Offline training (Algorithm 1) is :mod:`pice_tuner.offline`, online training
(Algorithm 2) :mod:`pice_tuner.online`.

Weight vectors ``w`` use the svec convention of :mod:`pice_tuner.qfunction`, so
||w||_2 = ||H||_F.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cache
from typing import Literal

import numpy as np
import osqp
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import lapack

from pice_tuner.qfunction import (
    dykstra_projection,
    is_feasible,
    matrix_to_weights,
    min_eigenvalue,
    project_psd_ball,
    quadratic_features,
    weights_to_matrix,
)
from pice_tuner.samples import SampleSet

# OSQP settings of the policy-improvement QP. Polishing is off because OSQP 1.x
# prints "Polishing not needed" to stdout, regardless of `verbose`, whenever no
# bound is active, which is the common case of a single online state; the tight
# ADMM tolerances give the accuracy polishing would. Warm starting is off so that
# an action depends on (H, x) only, not on the states asked before (replays of
# logged sessions reproduce exactly).
_OSQP_SETTINGS = {
    "verbose": False,
    "polishing": False,
    "warm_starting": False,
    "eps_abs": 1e-10,
    "eps_rel": 1e-10,
    "max_iter": 20000,
}


@dataclass(frozen=True)
class PiceConfig:
    """Parameters of PICE for one phase.

    Attributes
    ----------
    alpha : float
        Discount factor (0.9; lab's code, the seed's digits were lost).
    delta : float
        Radius of the Frobenius ball of eq. 21 (100; lab's code).
    r_s_diag : tuple of float, length 2
        Diagonal of R_s on scaled states (1, 0.5); pinned by eps_b = 0.043.
    r_a_diag : tuple of float, length 3
        Diagonal of R_a on normalised actions (1e-5 each). **Inferred and
        unconfirmed**: a default of the lab's code, the seed's digits were lost.
    eps_a : float
        Offline tolerance on ||r_i - r_(i-1)|| (1e-4; lab's code).
    max_offline_iterations : int
        Cap on policy iterations of Algorithm 1 (50; not in the seed).
    action_low, action_high : float
        Bounds of the admissible normalised action box U, per component (-1, 1).
    evaluation : {"exact", "paper"}
        Policy-evaluation method, see :func:`solve_projected_bellman`.
    paper_inner_iterations : int or None
        Inner iterations of the paper schedule; None means N + 1 for N samples,
        the ``for j = 0, ..., N`` of Algorithm 1.
    paper_projection : {"composite", "dykstra"}
        Projection used by the paper schedule: the exact closed form, or the
        seed's Dykstra iteration (1e-4, 500 iterations; slow, same point).
    admm_tol : float
        Absolute and relative tolerance of the ADMM fallback of the constrained
        least-squares solve (implementation choice, not from the seed).
    admm_max_iter : int
        Iteration cap of that fallback (implementation choice).
    cycle_rule : {"none", "best"}
        What offline policy iteration does when it revisits an earlier iterate
        instead of converging: "none" iterates on to the cap and keeps the last
        iterate; "best" (default) stops and keeps the member of the cycle whose
        policy has the lowest estimated cost. The seed says nothing about
        cycles; with the box active, quadratic-Q policy iteration settles into
        them on noise-free LQ data (benchmarks/pice_lqr.py), and the last
        iterate of a 2-cycle can be its worse member.
    cycle_tol : float
        A revisit is ||H_(i+1) - H_j||_F <= max(eps_a, cycle_tol ||H_(i+1) -
        H_i||_F) for some 1 <= j < i (H_0, the initial guess, is no policy's
        Q). 0 (default) asks for an exact repeat; the iterates approach a cycle
        geometrically, and 0.05-0.2 finds it 5-20 iterations earlier with the
        same members (benchmarks/pice_lqr.py; the calibrated preset uses 0.2).
    cycle_estimate : {"q", "model"}
        Cost estimate that picks a cycle's member: "q" (default), the mean of
        Q_pi(x, pi(x)) over the data's states from the policy's own evaluation
        (:func:`estimated_cost`, model-free); "model", the policy's discounted
        cost on a linear model fitted to the data (:func:`model_cost`), which
        picked the cheaper member more often on the LQ benchmark (the Q of a
        saturating policy is not quadratic, so its quadratic fit misranks).
    cost_floor : bool
        Evaluate over H - blkdiag(R_s, R_a) PSD (and ||H||_F <= delta) instead
        of H PSD. **Not in the seed.** Every convex Q is the stage cost plus
        alpha V(x') with V convex, so this loses no true Q-function of a linear
        policy, and it keeps H_uu >= R_a, i.e. the greedy policy's gain finite,
        where noisy data make the least-squares H indefinite.
    acceleration : {"none", "secant"}
        Offline policy iteration's step. "none" (default, the seed's):
        H_(i+1) = T(H_i), the evaluation of H_i's greedy policy. "secant":
        after two plain steps whose residuals f = T(H) - H shrink along one
        direction (f_i ~ rho f_(i-1), 0 < |rho| <= ``offline.SECANT_MAX_RATIO``), the next
        iterate is the limit of that geometric tail, T(H_i) + rho / (1 - rho) f_i,
        projected onto E; it is kept only if its own residual
        ||T(H_e) - H_e|| is below the plain step's ||f_i|| (the projected Bellman
        residual drops), otherwise training resumes from T(H_i), one evaluation
        later. **Not in the seed.** See :func:`pice_tuner.offline.train_offline`.
    final_check : {"none", "model"}
        Which policy offline training returns. "none" (default, the seed's): the
        last iterate's (or a cycle's chosen member). "model": that policy's
        discounted cost on a linear model fitted to the data
        (:func:`pice_tuner.offline.model_cost`) is compared with that of every
        policy training evaluated, the initial one included, and the cheapest is
        returned where it costs less than the last.
        **Not in the seed.** Exact policy improvement never raises the cost, so
        a last policy the data's own model rates worse than an earlier one is
        an artefact of the sampled evaluation: on 15 noisy samples
        (15 equations for the 15 entries of H) LSTD can settle on a policy whose
        closed loop diverges, at 4e5x the optimum (benchmarks/pice_lqr.py, system 135).
    saturated_weight : float
        Weight in policy evaluation of the samples whose next action pi(x')
        under the evaluated policy is clipped by the box (a component within
        ``SATURATION_MARGIN`` of a bound), the others weighing 1; applied only
        where at least ``UNSATURATED_MIN_FACTOR`` times the number of unknowns
        of H are unclipped, otherwise every sample weighs 1. 1 (default, the
        seed's): every sample alike; 0 drops the clipped ones. **Not in the
        seed.** A saturating policy's true Q is not quadratic where its next
        action is clipped, and those samples bend the quadratic fit
        (benchmarks/pice_lqr.py).
    """

    alpha: float = 0.9
    delta: float = 100.0
    r_s_diag: tuple[float, ...] = (1.0, 0.5)
    r_a_diag: tuple[float, ...] = (1e-5, 1e-5, 1e-5)
    eps_a: float = 1e-4
    max_offline_iterations: int = 50
    action_low: float = -1.0
    action_high: float = 1.0
    evaluation: Literal["exact", "paper"] = "exact"
    paper_inner_iterations: int | None = None
    paper_projection: Literal["composite", "dykstra"] = "composite"
    admm_tol: float = 1e-9
    admm_max_iter: int = 20000
    cycle_rule: Literal["none", "best"] = "best"
    cycle_tol: float = 0.0
    cycle_estimate: Literal["q", "model"] = "q"
    cost_floor: bool = False
    acceleration: Literal["none", "secant"] = "none"
    final_check: Literal["none", "model"] = "none"
    saturated_weight: float = 1.0

    def __post_init__(self) -> None:
        if not 0.0 < self.alpha < 1.0:
            raise ValueError(f"alpha must lie in (0, 1), got {self.alpha}")
        if self.delta <= 0.0 or self.eps_a <= 0.0 or self.admm_tol <= 0.0:
            raise ValueError("delta, eps_a and admm_tol must be positive")
        if min(self.r_s_diag) < 0.0 or min(self.r_a_diag) < 0.0:
            raise ValueError("R_s and R_a must be PSD (non-negative diagonals)")
        if not self.action_low < self.action_high:
            raise ValueError("action_low must be below action_high")
        if self.evaluation not in ("exact", "paper"):
            raise ValueError(f"unknown evaluation method {self.evaluation!r}")
        if self.paper_projection not in ("composite", "dykstra"):
            raise ValueError(f"unknown projection {self.paper_projection!r}")
        if self.paper_inner_iterations is not None and self.paper_inner_iterations < 1:
            raise ValueError("paper_inner_iterations must be >= 1 or None")
        if self.max_offline_iterations < 1 or self.admm_max_iter < 1:
            raise ValueError("iteration caps must be >= 1")
        if self.cycle_rule not in ("none", "best"):
            raise ValueError(f"unknown cycle rule {self.cycle_rule!r}")
        if self.cycle_tol < 0.0:
            raise ValueError(f"cycle_tol must not be negative, got {self.cycle_tol}")
        if self.cycle_estimate not in ("q", "model"):
            raise ValueError(f"unknown cycle estimate {self.cycle_estimate!r}")
        if self.acceleration not in ("none", "secant"):
            raise ValueError(f"unknown acceleration {self.acceleration!r}")
        if self.final_check not in ("none", "model"):
            raise ValueError(f"unknown final check {self.final_check!r}")
        if not 0.0 <= self.saturated_weight <= 1.0:
            raise ValueError(f"saturated_weight must lie in [0, 1], got {self.saturated_weight}")

    @property
    def n_x(self) -> int:
        """State dimension."""
        return len(self.r_s_diag)

    @property
    def n_u(self) -> int:
        """Action dimension."""
        return len(self.r_a_diag)

    def cost_matrices(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(R_s, R_a)`` as matrices, shapes (n_x, n_x) and (n_u, n_u)."""
        return np.diag(self.r_s_diag), np.diag(self.r_a_diag)


def stage_cost(x: ArrayLike, u: ArrayLike, R_s: ArrayLike, R_a: ArrayLike) -> NDArray[np.float64]:
    """Stage cost g = x' R_s x + u' R_a u (seed eq. 5).

    Parameters
    ----------
    x : array_like, shape (..., n_x)
        Scaled states.
    u : array_like, shape (..., n_u)
        Normalised actions.
    R_s, R_a : array_like, shapes (n_x, n_x), (n_u, n_u)
        PSD weights.

    Returns
    -------
    g : ndarray, shape (...)
        Dimensionless cost.
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    return np.einsum("...i,ij,...j->...", x, R_s, x) + np.einsum("...i,ij,...j->...", u, R_a, u)


_GAIN_MAX_COND = 1e12  # H_uu condition number above which GreedyPolicy.gain is undefined


class GreedyPolicy:
    """pi(x) = argmin over u in the box of [x; u]' H [x; u] (seed eq. 19).

    For a fixed H the QP in u is  min_u  (1/2) u' P u + q' u  subject to
    low <= u <= high, with P = 2 H_uu and q = 2 H_ux x. OSQP solves it. The
    solver for single states is set up once per policy and only ``q`` changes
    between calls (no warm start, so results do not depend on call order). A
    batch of N states is one block-diagonal OSQP problem of 3N variables, set up
    once per policy and batch size, so that the offline loop makes one solver
    call per iteration.

    If OSQP does not report "solved" (it can stall on a nearly singular P), the
    action falls back to the clipped minimum-norm unconstrained minimiser, and :attr:`fallback_count` counts it.

    Parameters
    ----------
    H : array_like, shape (n_x + n_u, n_x + n_u)
        Symmetric PSD Q-function matrix.
    n_x : int
        State dimension (the leading block of z).
    low, high : float
        Action box, per component.
    """

    def __init__(self, H: ArrayLike, n_x: int, low: float = -1.0, high: float = 1.0) -> None:
        H = np.asarray(H, dtype=float)
        self.H = 0.5 * (H + H.T)
        self.n_x = n_x
        self.n_u = H.shape[0] - n_x
        self.low = low
        self.high = high
        self._P = 2.0 * self.H[n_x:, n_x:]
        self._Qx = 2.0 * self.H[n_x:, :n_x]  # q = Qx @ x
        self._single: osqp.OSQP | None = None
        self._stacked: osqp.OSQP | None = None
        self._stacked_n = 0
        self.fallback_count = 0

    @property
    def gain(self) -> NDArray[np.float64]:
        """Unconstrained linear gain K_unc = -H_uu^-1 H_ux, shape (n_u, n_x).

        All NaN when H_uu is not numerically positive definite (condition number
        above 1e12): the unconstrained minimiser is then not unique, or is set by
        rounding, and no gain describes the policy (a pseudo-inverse reported
        gains 10-50x too large there). :attr:`PiceConfig.cost_floor`
        keeps H_uu >= R_a.
        """
        eig = np.linalg.eigvalsh(self._P)
        if eig[0] <= _GAIN_MAX_COND**-1 * max(eig[-1], 0.0) or eig[-1] <= 0.0:
            return np.full((self.n_u, self.n_x), np.nan)
        return -np.linalg.solve(self._P, self._Qx)

    def __call__(self, x: ArrayLike) -> NDArray[np.float64]:
        """Greedy action for one state, shape (n_x,) -> (n_u,)."""
        x = _finite_states(x, self.n_x, "x")
        q = self._Qx @ x
        if self._single is None:
            self._single = self._setup(1, q)
        else:
            self._single.update(q=q)
        res = self._single.solve(raise_error=False)
        if res.info.status_val == osqp.SolverStatus.OSQP_SOLVED:
            return np.clip(res.x, self.low, self.high)
        self.fallback_count += 1
        # The minimum-norm unconstrained minimiser, clipped: defined also for a singular H_uu.
        return np.clip(-np.linalg.pinv(self._P) @ q, self.low, self.high)

    def batch(self, xs: ArrayLike) -> NDArray[np.float64]:
        """Greedy actions for a batch of states, shape (N, n_x) -> (N, n_u)."""
        xs = _finite_states(xs, self.n_x, "xs", batch=True)
        n = xs.shape[0]
        if n == 0:
            return np.zeros((0, self.n_u))
        q = (xs @ self._Qx.T).ravel()
        if self._stacked is None or self._stacked_n != n:
            self._stacked, self._stacked_n = self._setup(n, q), n
        else:
            self._stacked.update(q=q)
        res = self._stacked.solve(raise_error=False)
        if res.info.status_val == osqp.SolverStatus.OSQP_SOLVED:
            return np.clip(res.x.reshape(n, self.n_u), self.low, self.high)
        # One stalled block spoils the stacked status: retry state by state.
        return np.array([self(x) for x in xs])

    def _setup(self, n: int, q: NDArray[np.float64]) -> osqp.OSQP:
        """OSQP problem of ``n`` independent copies of the box QP."""
        m = self.n_u
        # Upper triangle of each block, stored densely (explicit zeros kept) so the
        # sparsity pattern does not depend on the values of H.
        rows, cols = np.triu_indices(m)
        order = np.lexsort((rows, cols))  # CSC: column-major
        rows, cols = rows[order], cols[order]
        offsets = np.repeat(np.arange(n) * m, rows.size)
        P = sp.csc_matrix(
            (np.tile(self._P[rows, cols], n), (np.tile(rows, n) + offsets,
                                                np.tile(cols, n) + offsets)),
            shape=(n * m, n * m),
        )
        solver = osqp.OSQP(algebra="builtin")
        solver.setup(
            P=P, q=q, A=sp.identity(n * m, format="csc"),
            l=np.full(n * m, self.low), u=np.full(n * m, self.high), **_OSQP_SETTINGS,
        )
        return solver


def _finite_states(x: ArrayLike, n_x: int, name: str, batch: bool = False) -> NDArray[np.float64]:
    x = np.asarray(x, dtype=float)
    shape_ok = x.ndim == 2 and x.shape[1] == n_x if batch else x.shape == (n_x,)
    if not shape_ok:
        want = f"(N, {n_x})" if batch else f"({n_x},)"
        raise ValueError(f"{name} must have shape {want}, got {x.shape}")
    if not np.isfinite(x).all():
        raise ValueError(f"{name} has non-finite values; filter the samples first")
    return x


def project_feasible(H: ArrayLike, config: PiceConfig) -> NDArray[np.float64]:
    """The nearest matrix (Frobenius) of the evaluation's feasible set E.

    E is H PSD with ||H||_F <= delta or, with ``config.cost_floor``, H -
    blkdiag(R_s, R_a) PSD in the ball of radius delta - ||blkdiag(R_s, R_a)||_F
    (the set :func:`evaluate_policy` solves over).
    """
    H = np.asarray(H, dtype=float)
    if not config.cost_floor:
        return project_psd_ball(H, config.delta)
    R_s, R_a = config.cost_matrices()
    floor = np.block([[R_s, np.zeros((config.n_x, config.n_u))],
                      [np.zeros((config.n_u, config.n_x)), R_a]])
    return project_psd_ball(H - floor, config.delta - float(np.linalg.norm(floor))) + floor


def make_policy(H: ArrayLike, config: PiceConfig) -> GreedyPolicy:
    """Policy improvement (eq. 19): the greedy policy of ``H`` on the config's box."""
    return GreedyPolicy(H, config.n_x, config.action_low, config.action_high)


def initial_matrix(initial_H: ArrayLike | None, config: PiceConfig) -> NDArray[np.float64]:
    """r_initial as a symmetric (n, n) matrix; the identity when not given.

    Raises
    ------
    ValueError
        If ``initial_H`` is not a finite (n, n) matrix.
    """
    n = config.n_x + config.n_u
    if initial_H is None:
        # r_initial is not given in the seed. The identity is PSD, inside the
        # ball, and its greedy policy is u = 0 ("leave the impedance alone").
        return np.eye(n)
    H = np.asarray(initial_H, dtype=float)
    if H.shape != (n, n) or not np.isfinite(H).all():
        raise ValueError(f"initial_H must be a finite ({n}, {n}) matrix, got shape {H.shape}")
    return 0.5 * (H + H.T)


@dataclass(frozen=True)
class LstdSystem:
    """Sample estimate of the projected Bellman equation (seed eq. 17).

    A = 1/(N+1) sum_n phi(z_n) (phi(z_n) - alpha phi(z'_n))',
    b = 1/(N+1) sum_n phi(z_n) g_n,  with z = [x; u] and z' = [x'; pi(x')].

    In matrix form A = Phi' D / (N+1) and b = Phi' g / (N+1), with the
    features Phi (N, m) of z, Phi_next of z', D = Phi - alpha Phi_next and the
    costs g (N,). With the thin SVD Phi = U S V' (rank k), A r = b holds
    exactly where U' D r = U' g (V S is injective), so the two have the same
    solutions wherever the equation is consistent; A_orth = U' D and
    b_orth = U' g are that second form. Its condition number is about
    cond(D), A's up to cond(Phi) cond(D): on 15 noise-free samples
    (benchmarks/pice_lqr.py, system 289) 2.7e4 against 2.0e7, and solving
    A r = b loses the difference in digits.

    Attributes
    ----------
    A : ndarray, shape (m, m)
    b : ndarray, shape (m,)
    n_used : int
        Samples that entered A and b.
    n_dropped : int
        Samples removed for non-finite values before building A and b.
    A_orth : ndarray, shape (k, m)
        U' D, k = rank of Phi (singular values above max(N, m) eps times the
        largest, numpy's rank rule).
    b_orth : ndarray, shape (k,)
        U' g.
    """

    A: NDArray[np.float64]
    b: NDArray[np.float64]
    n_used: int
    n_dropped: int
    A_orth: NDArray[np.float64]
    b_orth: NDArray[np.float64]


# saturated_weight < 1: a next action within this of a bound counts as clipped, and the clipped
# samples are weighted down only where at least this many times the unknowns of H are unclipped.
SATURATION_MARGIN = 1e-6
UNSATURATED_MIN_FACTOR = 2


def build_lstd(samples: SampleSet, policy: GreedyPolicy, alpha: float,
               saturated_weight: float = 1.0) -> LstdSystem:
    """LSTD-Q system of the target ``policy`` from off-policy samples.

    The next action is the target policy's own, u' = pi(x'), so the importance
    ratio of eq. 18 (indicator of u' = pi(x') over the behaviour density) is
    accounted for by construction, as in LSPI. Samples with a non-finite value
    are dropped first (:meth:`SampleSet.filter_valid`) and counted. With
    ``saturated_weight`` below 1, the samples whose u' is clipped by the box
    weigh that much, where enough are unclipped (:attr:`PiceConfig.saturated_weight`):
    their rows of Phi, D and g are scaled by its square root (A = Phi' W D,
    b = Phi' W g); at 0 they are left out (not counted in ``n_dropped``, and
    ``n_used`` is what was fitted).

    Raises
    ------
    ValueError
        If no finite sample is left.
    """
    clean, n_dropped = samples.filter_valid()
    n = len(clean)
    if n == 0:
        raise ValueError(f"no finite samples to evaluate ({n_dropped} dropped)")
    u_next = policy.batch(clean.x_next)
    root_weight = np.ones(n)
    if saturated_weight < 1.0:
        margin = SATURATION_MARGIN * (policy.high - policy.low)
        inside = ((u_next > policy.low + margin) & (u_next < policy.high - margin)).all(axis=1)
        n_z = clean.x.shape[1] + clean.u.shape[1]
        if inside.sum() >= UNSATURATED_MIN_FACTOR * n_z * (n_z + 1) // 2:
            root_weight = np.where(inside, 1.0, np.sqrt(saturated_weight))
            kept = root_weight > 0.0
            clean, u_next, root_weight, n = clean.select(kept), u_next[kept], root_weight[kept], int(kept.sum())
    phi = quadratic_features(np.hstack([clean.x, clean.u])) * root_weight[:, None]
    phi_next = quadratic_features(np.hstack([clean.x_next, u_next])) * root_weight[:, None]
    g = clean.g * root_weight
    difference = phi - alpha * phi_next
    A = phi.T @ difference / (n + 1)
    b = phi.T @ g / (n + 1)
    U, sv, _ = np.linalg.svd(phi, full_matrices=False)
    U = U[:, sv > sv[0] * max(phi.shape) * np.finfo(float).eps]
    return LstdSystem(A, b, n, n_dropped, U.T @ difference, U.T @ g)


@dataclass(frozen=True)
class EvaluationInfo:
    """How one policy evaluation was solved.

    Attributes
    ----------
    method : {"lstsq", "ipm", "admm", "paper"}
        "lstsq": the unconstrained solution of A r = b was feasible and is the
        answer; "ipm": the constrained least-squares problem was solved by the
        interior-point method; "admm": by the ADMM fallback; "paper": the
        literal eq. 20-22 schedule.
    iterations : int
        Iterations of the iterative solver(s) (0 for "lstsq").
    residual : float
        ||A r - b||_2 at the returned r.
    gap : float
        Certified bound on how far 1/2 ||A r - b||^2 is above its minimum over E
        (0 for "lstsq", NaN where no certificate is computed: "admm", "paper").
    cond : float
        2-norm condition number of A.
    min_eig, norm : float
        Smallest eigenvalue and Frobenius norm of the returned H.
    n_used, n_dropped : int
        Samples used, and dropped for non-finite values.
    """

    method: Literal["lstsq", "ipm", "admm", "paper"]
    iterations: int
    residual: float
    gap: float
    cond: float
    min_eig: float
    norm: float
    n_used: int = 0
    n_dropped: int = 0


def evaluate_policy(
    samples: SampleSet,
    policy: GreedyPolicy,
    config: PiceConfig,
    warm_start: ArrayLike | None = None,
) -> tuple[NDArray[np.float64], EvaluationInfo]:
    """Policy evaluation (eq. 16-22): the Q-function matrix of the target ``policy``.

    Builds :func:`build_lstd` (non-finite samples dropped and counted in
    ``info.n_dropped``) and solves it with :func:`solve_projected_bellman`, over
    H PSD or, with ``config.cost_floor``, over H - blkdiag(R_s, R_a) PSD.

    Returns
    -------
    H : ndarray, shape (n_x + n_u, n_x + n_u)
        PSD (>= blkdiag(R_s, R_a) with the cost floor), inside the ball of
        radius ``config.delta``.
    info : EvaluationInfo
    """
    system = build_lstd(samples, policy, config.alpha, config.saturated_weight)
    n = config.n_x + config.n_u
    if not config.cost_floor:
        return solve_projected_bellman(system, n, config, warm_start)
    # H = G + M with G = blkdiag(R_s, R_a) and M PSD: solve for M on the shifted system,
    # in the ball of radius delta - ||G|| so that ||H|| <= delta still holds.
    R_s, R_a = config.cost_matrices()
    floor = np.block([[R_s, np.zeros((config.n_x, config.n_u))],
                      [np.zeros((config.n_u, config.n_x)), R_a]])
    w_floor = matrix_to_weights(floor)
    shifted = replace(system, b=system.b - system.A @ w_floor,
                      b_orth=system.b_orth - system.A_orth @ w_floor)
    inner = replace(config, delta=config.delta - float(np.linalg.norm(floor)))
    start = None if warm_start is None else np.asarray(warm_start, dtype=float) - w_floor
    M, info = solve_projected_bellman(shifted, n, inner, start)
    H = M + floor
    return H, replace(info, residual=float(np.linalg.norm(system.A @ matrix_to_weights(H) - system.b)),
                      min_eig=min_eigenvalue(H), norm=float(np.linalg.norm(H)))


def solve_projected_bellman(
    system: LstdSystem,
    n: int,
    config: PiceConfig,
    warm_start: ArrayLike | None = None,
) -> tuple[NDArray[np.float64], EvaluationInfo]:
    """Solve the sample projected Bellman equation (eq. 16) over E = PSD ∩ ball.

    Methods (``config.evaluation``):

    "exact" (default)
        Solve A r = b by ``numpy.linalg.lstsq`` (minimum-norm least squares: a
        rank-deficient A, e.g. an action component that never varied, gives zero
        weight to the unidentifiable directions, the vanishing-ridge limit), in
        its orthogonal form A_orth r = b_orth (:class:`LstdSystem`), which has
        the same solutions and loses cond(Phi) fewer digits. If
        H(r) is PSD (min eigenvalue >= -1e-9) and ||H||_F <= delta, r solves the
        variational inequality (16) with zero residual and is returned.
        Otherwise solve the convex problem

            min_r 1/2 ||A r - b||^2  subject to  H(r) PSD,  ||H(r)||_F <= delta.

        It replaces the VI (16), whose A has an indefinite symmetric part
        off-policy, so projection methods on the VI carry no convergence
        guarantee; the two coincide when the unconstrained solution is feasible.
        Solver: a primal-dual interior-point method on the PSD cone (below),
        which returns a duality-gap certificate (``info.gap``); if it does not
        reach its tolerance, or its answer lies outside the ball, ADMM (below),
        which converges for every starting point, finishes the job.
    "paper"
        The literal eq. 20-22 schedule r_(j+1) = Proj_E(r_j - gamma_j (A r_j - b)),
        r_0 = 0, gamma_j = 1/(j+1). The steps vanish before the iterates reach the
        solution (gain errors of 73-90 % on LQ data, pice-parameters.md); kept to
        reproduce the seed and compare.

    Parameters
    ----------
    system : LstdSystem
        A (m, m) and b (m,), and their orthogonal form, from :func:`build_lstd`;
        m = n (n + 1) / 2.
    n : int
        Dimension of z = [x; u].
    config : PiceConfig
    warm_start : array_like, shape (m,), optional
        Starting weights of the ADMM fallback (e.g. the previous policy's).

    Returns
    -------
    H : ndarray, shape (n, n)
        Symmetric, PSD (min eigenvalue >= -1e-9) and ||H||_F <= delta.
    info : EvaluationInfo
    """
    A, b = system.A, system.b
    sv = np.linalg.svd(A, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    if config.evaluation == "paper":
        r, iterations = _paper_schedule(A, b, n, config, system.n_used)
        method, gap = "paper", float("nan")
    else:
        # A r = b in its orthogonal form (LstdSystem): the same solutions, fewer digits lost.
        r = np.linalg.lstsq(system.A_orth, system.b_orth, rcond=None)[0]
        method, iterations, gap = "lstsq", 0, 0.0
        if not is_feasible(weights_to_matrix(r, n), config.delta):
            start = r if warm_start is None else np.asarray(warm_start, dtype=float)
            r, iterations, gap, method = _constrained_lstsq(A, b, n, start, config)
    H = weights_to_matrix(r, n)
    info = EvaluationInfo(
        method=method,
        iterations=iterations,
        residual=float(np.linalg.norm(A @ r - b)),
        gap=gap,
        cond=cond,
        min_eig=min_eigenvalue(H),
        norm=float(np.linalg.norm(H)),
        n_used=system.n_used,
        n_dropped=system.n_dropped,
    )
    return H, info


def _project_weights(r: NDArray[np.float64], n: int, radius: float) -> NDArray[np.float64]:
    # Euclidean projection in w-space = Frobenius projection of H (svec convention).
    return matrix_to_weights(project_psd_ball(weights_to_matrix(r, n), radius))


def _constrained_lstsq(
    A: NDArray[np.float64], b: NDArray[np.float64], n: int, start: NDArray[np.float64],
    config: PiceConfig,
) -> tuple[NDArray[np.float64], int, float, Literal["ipm", "admm"]]:
    """min 1/2 ||A r - b||^2 over E: interior point first, ADMM if it fails.

    The ball is handled by its multiplier: if the PSD-only minimiser lies outside
    the ball, the minimiser over E is the PSD-only minimiser of the objective plus
    (lam / 2) ||r||^2 for the lam >= 0 at which its norm equals delta (KKT of the
    ball constraint); ||r(lam)|| decreases in lam, and lam is found by a
    safeguarded secant (Illinois) search, each trial one interior-point solve.
    """
    G = A.T @ A
    c = A.T @ b
    # Scale so that ||G||_2 = 1: the interior-point tolerances are then relative.
    scale = float(np.linalg.eigvalsh(G)[-1])
    G, c = G / scale, c / scale
    f0 = 0.5 * float(b @ b) / scale  # 1/2 x'Gx - c'x + f0 = 1/2 ||A r - b||^2 / scale
    x, z, iterations, certified = _ipm_psd_qp(G, c, n, config.delta, f0)
    lam = 0.0
    if certified and np.linalg.norm(x) > config.delta:
        x, z, lam, more, certified = _ipm_on_sphere(G, c, n, config.delta, f0,
                                                    float(np.linalg.norm(x)))
        iterations += more
    if certified:
        gap = _certificate(G, c, x, z, lam, config.delta, float(np.linalg.eigvalsh(G)[0])) * scale
        # The iterate is strictly PD and inside the ball; projecting guards rounding.
        return _project_weights(x, n, config.delta), iterations, gap, "ipm"
    r, admm_iterations = _admm_constrained_lstsq(G, c, n, start, config)
    return r, iterations + admm_iterations, float("nan"), "admm"


def _certificate(
    G: NDArray[np.float64], c: NDArray[np.float64], x: NDArray[np.float64],
    z: NDArray[np.float64], lam: float, radius: float, lam_min: float,
) -> float:
    """Bound on f(x) - min_E f for f = 1/2 x'Gx - c'x, from a PSD dual z.

    With R = (G + lam I) x - c - z and d = ||y - x||, convexity of f with
    modulus ``lam_min`` (the smallest eigenvalue of G) gives for every y in E
    f(x) - f(y) <= -z'(y - x) - R'(y - x) + lam x'(y - x) - lam_min d^2 / 2
                <= <X, Z> + min(||R|| (||x|| + radius), ||R||^2 / (2 lam_min))
                   + lam ||x|| (radius - ||x||),
    using <Y, Z> >= 0, d <= ||x|| + radius, max_d ||R|| d - lam_min d^2 / 2 and
    x'y <= ||x|| radius. The strong-convexity term does not grow with the
    radius, so an inactive ball of any size certifies as fast as a small one.
    """
    norm_x = float(np.linalg.norm(x))
    residual = float(np.linalg.norm(G @ x + lam * x - c - z))
    residual_term = residual * (norm_x + radius)
    if lam_min > 0.0:
        residual_term = min(residual_term, residual**2 / (2.0 * lam_min))
    return float(x @ z) + residual_term + lam * norm_x * max(radius - norm_x, 0.0)


def _ipm_on_sphere(
    G: NDArray[np.float64], c: NDArray[np.float64], n: int, radius: float, f0: float,
    norm_at_zero: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64], float, int, bool]:
    """Find lam with ||x(lam)|| = radius, x(lam) the PSD-only minimiser with ridge lam.

    ``norm_at_zero`` is ||x(0)|| (> radius), already computed by the caller.
    Root of phi(lam) = 1/||x(lam)|| - 1/radius, increasing in lam and nearly
    linear (as in trust-region solvers), negative at 0 and >= 0 at
    lam = ||c|| / radius (on a cone, x'(G + lam I) x = c'x, so
    ||x(lam)|| <= ||c|| / lam). Returns the iterate on the feasible side.
    """
    eye = np.eye(c.size)

    def trial(lam: float) -> tuple[NDArray[np.float64], NDArray[np.float64], int, bool, float]:
        x, z, k, ok = _ipm_psd_qp(G + lam * eye, c, n, radius, f0)
        norm = float(np.linalg.norm(x))
        return x, z, k, ok, (1.0 / norm if norm > 0.0 else np.inf) - 1.0 / radius

    lo, phi_lo = 0.0, 1.0 / norm_at_zero - 1.0 / radius
    hi = float(np.linalg.norm(c)) / radius
    x_hi, z_hi, iterations, ok, phi_hi = trial(hi)
    side = 0
    for _ in range(50):
        if not ok or phi_hi <= 1e-10 / radius or hi - lo <= 1e-13 * hi:
            break
        lam = hi - phi_hi * (hi - lo) / (phi_hi - phi_lo)
        x, z, k, ok, phi = trial(lam)
        iterations += k
        if phi >= 0.0:
            hi, phi_hi, x_hi, z_hi = lam, phi, x, z
            phi_lo = phi_lo / 2.0 if side == 1 else phi_lo  # Illinois: unstick the old end
            side = 1
        else:
            lo, phi_lo = lam, phi
            phi_hi = phi_hi / 2.0 if side == -1 else phi_hi
            side = -1
    return x_hi, z_hi, hi, iterations, ok


@cache
def _svec_to_vec(n: int) -> NDArray[np.float64]:
    """Matrix S, shape (n*n, m), with S @ svec(Y) = vec(Y) (row-major) for symmetric Y."""
    m = n * (n + 1) // 2
    S = np.stack([weights_to_matrix(e, n).ravel() for e in np.eye(m)], axis=1)
    S.setflags(write=False)
    return S


# Stopping rule of the interior-point method, on the problem scaled to ||G|| = 1:
# the certificate gap (see _certificate) <= max(_IPM_ABS_TOL (1 + ||x||^2),
# _IPM_REL_TOL * objective). The absolute term is near double precision on purpose
# (the weak directions of A are set by it); the relative term lets problems with a
# large objective stop where rounding stalls mu.
_IPM_ABS_TOL = 1e-15
_IPM_REL_TOL = 1e-10
_IPM_MAX_ITER = 60


def _ipm_psd_qp(
    G: NDArray[np.float64], c: NDArray[np.float64], n: int, radius: float, f0: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], int, bool]:
    """Primal-dual interior point for min 1/2 x'Gx - c'x subject to smat(x) PSD.

    ``f0`` is the constant that makes 1/2 x'Gx - c'x + f0 the (non-negative)
    least-squares objective, for the relative stopping test; ``radius`` bounds
    the feasible points in the certificate.

    The KKT conditions are the monotone semidefinite complementarity problem
    G x - c = z, X = smat(x) PSD, Z = smat(z) PSD, X Z = 0. Each iteration takes
    a Mehrotra predictor-corrector step along the HKM direction (Helmberg-Rendl-
    Vanderbei-Wolkowicz; Kojima-Shindoh-Hara), whose Newton system in svec
    coordinates is (G + S' (X^-1 kron Z) S) dx = rhs (symmetric positive
    definite), with a 0.99 fraction-to-the-boundary step and an infeasible start
    X = Z = I. Optimality is certified afterwards by :func:`_certificate`, which
    holds for any PSD pair (x, z), whatever path produced it. The 5 x 5 and
    15 x 15 factorisations call LAPACK directly because numpy's wrappers cost
    more than the arithmetic at this size.

    Returns
    -------
    x, z : ndarray, shape (m,)
        Last primal and dual iterates (both positive definite as matrices).
    iterations : int
    certified : bool
        Whether the stopping rule was met.
    """
    S = _svec_to_vec(n)
    lam_min = float(np.linalg.eigvalsh(G)[0])
    X = np.eye(n)
    Z = np.eye(n)
    x = matrix_to_weights(X)
    z = matrix_to_weights(Z)
    certified = False
    iterations = 0
    for iterations in range(1, _IPM_MAX_ITER + 1):  # noqa: B007 (count is returned)
        Gx = G @ x
        residual = Gx - c - z
        gap = _certificate(G, c, x, z, 0.0, radius, lam_min)
        if gap <= max(_IPM_ABS_TOL * (1.0 + x @ x), _IPM_REL_TOL * (0.5 * x @ Gx - c @ x + f0)):
            certified = True
            break
        mu = float(x @ z) / n  # svec inner product = <X, Z>
        L, info = lapack.dpotrf(X, lower=True)
        if info != 0:
            break  # lost definiteness to rounding: keep the last iterate
        X_inv = np.tril(lapack.dpotri(L, lower=True)[0])
        X_inv = X_inv + np.tril(X_inv, -1).T
        kron = (X_inv[:, None, :, None] * Z[None, :, None, :]).reshape(n * n, n * n)
        newton = G + S.T @ kron @ S
        rhs = c - Gx
        # Predictor (affine-scaling) direction, then Mehrotra's centring sigma.
        dx, ok = _solve_spd(newton, rhs)
        if not ok:
            break
        dz = G @ dx + residual
        dX, dZ = weights_to_matrix(dx, n), weights_to_matrix(dz, n)
        step = min(1.0, _max_step(X, dX), _max_step(Z, dZ))
        mu_aff = float((x + step * dx) @ (z + step * dz)) / n
        sigma = (mu_aff / mu) ** 3
        second_order = X_inv @ dX @ dZ
        rhs = (rhs + sigma * mu * matrix_to_weights(X_inv)
               - matrix_to_weights(0.5 * (second_order + second_order.T)))
        dx, ok = _solve_spd(newton, rhs)
        if not ok:
            break
        dz = G @ dx + residual
        dX, dZ = weights_to_matrix(dx, n), weights_to_matrix(dz, n)
        step = min(1.0, 0.99 * _max_step(X, dX), 0.99 * _max_step(Z, dZ))
        if step < 1e-12:
            break  # stalled
        x = x + step * dx
        z = z + step * dz
        X, Z = weights_to_matrix(x, n), weights_to_matrix(z, n)
    return x, z, iterations, certified


def _solve_spd(M: NDArray[np.float64], v: NDArray[np.float64]) -> tuple[NDArray[np.float64], bool]:
    """Cholesky solve of M y = v; ok is False if M is not numerically PD."""
    _, y, info = lapack.dposv(M, v)
    return y, info == 0


def _max_step(X: NDArray[np.float64], dX: NDArray[np.float64]) -> float:
    """Largest t with X + t dX PSD, for X positive definite.

    The smallest generalised eigenvalue of dX v = lambda X v (LAPACK dsygv) is
    the smallest eigenvalue of L^-1 dX L^-T, L the Cholesky factor of X.
    """
    lam = lapack.dsygv(dX, X, jobz="N")[0][0]
    return float("inf") if lam >= 0.0 else -1.0 / lam


def _admm_constrained_lstsq(
    G: NDArray[np.float64], c: NDArray[np.float64], n: int, r0: NDArray[np.float64],
    config: PiceConfig,
) -> tuple[NDArray[np.float64], int]:
    """ADMM for min 1/2 r'Gr - c'r + indicator_E(s) subject to r = s.

    Boyd et al. (2011), scaled dual y, over-relaxation 1.6, fixed penalty
    rho = sqrt(lambda_min lambda_max) of G. Both terms are closed proper convex,
    so the iterates converge to a minimiser for any rho > 0, relaxation in (0, 2)
    and start; the s-update is the exact projection onto E, so the returned s is
    feasible whenever it stops, also at the ``admm_max_iter`` cap. Slow on an
    ill-conditioned G (thousands of iterations), hence only the fallback.
    """
    m = c.size
    eig = np.linalg.eigvalsh(G)
    rho = np.sqrt(max(eig[0], 1e-12 * eig[-1]) * eig[-1])
    solve_r = np.linalg.inv(G + rho * np.eye(m))  # well conditioned by + rho I
    relax = 1.6
    s = _project_weights(r0, n, config.delta)
    y = np.zeros(m)
    tol = config.admm_tol
    iterations = config.admm_max_iter
    for k in range(1, config.admm_max_iter + 1):
        r = solve_r @ (c + rho * (s - y))
        r_hat = relax * r + (1.0 - relax) * s
        s_old = s
        s = _project_weights(r_hat + y, n, config.delta)
        y = y + r_hat - s
        primal = np.linalg.norm(r - s)
        dual = rho * np.linalg.norm(s - s_old)
        scale = np.sqrt(m) * tol
        if (primal <= scale + tol * max(np.linalg.norm(r), np.linalg.norm(s))
                and dual <= scale + tol * rho * np.linalg.norm(y)):
            iterations = k
            break
    return s, iterations


def _paper_schedule(
    A: NDArray[np.float64], b: NDArray[np.float64], n: int, config: PiceConfig, n_samples: int
) -> tuple[NDArray[np.float64], int]:
    """Seed eq. 20 with gamma_j = 1/(j+1), starting at r_0 = 0 (Algorithm 1)."""
    iterations = config.paper_inner_iterations or n_samples + 1
    r = np.zeros(b.size)
    for j in range(iterations):
        step = r - (A @ r - b) / (j + 1)
        H = weights_to_matrix(step, n)
        if config.paper_projection == "dykstra":
            H = dykstra_projection(H, config.delta)
        else:
            H = project_psd_ball(H, config.delta)
        r = matrix_to_weights(H)
    return r, iterations
