"""Behaviour of the PICE core: Q basis, projections, evaluation, improvement, learners.

The central check is linear-quadratic: for x' = A x + B u and g = x'R_s x + u'R_a u
the Q-function of a linear policy is exactly quadratic, so offline PICE with exact
evaluation must land on the discounted LQR gain. All randomness is seeded.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
import scipy.linalg as sla
from pice_tuner.config import load_tuner_config
from pice_tuner.early_stop import EPS_B, early_stop_test
from pice_tuner.pice import (
    GreedyPolicy,
    OnlineConfig,
    OnlinePice,
    PiceConfig,
    build_lstd,
    evaluate_policy,
    make_policy,
    solve_projected_bellman,
    stage_cost,
    train_offline,
)
from pice_tuner.qfunction import (
    dykstra_projection,
    matrix_to_weights,
    min_eigenvalue,
    n_features,
    project_psd_ball,
    quadratic_features,
    quadratic_value,
    weights_to_matrix,
)
from pice_tuner.samples import Sample, SampleSet

ALPHA = 0.9
R_S = np.diag([1.0, 0.5])
R_A_LQ = 0.01 * np.eye(3)  # R_a = 1e-5 I makes the LQ check ill-posed; 0.01 I as in the reference
LQ_CONFIG = PiceConfig(r_a_diag=(0.01, 0.01, 0.01))
EIG_TOL = -1e-9


def lq_system(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Random stable system (spectral radius 0.6) with a weak actuator (B ~ 0.03).

    The weak actuator and small states (|x| <= 0.1) keep |K x'| < 1 on all
    samples, so the box U = [-1, 1]^3 is inactive and the Q-function of every
    greedy policy is exactly quadratic.
    """
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(2, 2))
    A *= 0.6 / np.max(np.abs(np.linalg.eigvals(A)))
    B = 0.03 * rng.normal(size=(2, 3))
    return A, B


def discounted_lqr(A, B, R_s, R_a, alpha):
    """Gain and Q matrix of min sum_k alpha^k g(x_k, u_k), x_{k+1} = A x_k + B u_k.

    With x~_k = alpha^(k/2) x_k and u~_k = alpha^(k/2) u_k the discounted cost is
    the undiscounted cost of x~_{k+1} = sqrt(alpha) A x~_k + sqrt(alpha) B u~_k, so
    V(x) = x'Px with P from the DARE of (sqrt(alpha) A, sqrt(alpha) B, R_s, R_a).
    Then Q*(x, u) = g(x, u) + alpha (Ax + Bu)' P (Ax + Bu), i.e.
    H = [[R_s + a A'PA, a A'PB], [a B'PA, R_a + a B'PB]], and K = -H_uu^-1 H_ux.
    """
    a = alpha
    P = sla.solve_discrete_are(np.sqrt(a) * A, np.sqrt(a) * B, R_s, R_a)
    H = np.block([[R_s + a * A.T @ P @ A, a * A.T @ P @ B],
                  [a * B.T @ P @ A, R_a + a * B.T @ P @ B]])
    K = -np.linalg.solve(H[2:, 2:], H[2:, :2])
    return K, H


def lq_samples(A, B, R_a, n, seed, x_range=0.1, noise=0.0) -> SampleSet:
    """Exploratory data: x uniform in a box, u uniform in [-1, 1]^3."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-x_range, x_range, (n, 2))
    u = rng.uniform(-1.0, 1.0, (n, 3))
    x_next = x @ A.T + u @ B.T + noise * rng.normal(size=(n, 2))
    g = stage_cost(x, u, R_S, R_a)
    return SampleSet(np.zeros(n, np.int8), x, u, g, x_next, meta={"subject": "LQ"})


def saturating_samples(n=105, seed=0) -> SampleSet:
    """Integrator-like phase (x' = x + B u + noise) whose greedy actions saturate.

    Its LSTD solutions are typically indefinite, which exercises the constrained
    solver.
    """
    rng = np.random.default_rng(seed)
    B = 0.15 * rng.normal(size=(2, 3))
    x = rng.uniform(-1.0, 1.0, (n, 2))
    u = rng.uniform(-1.0, 1.0, (n, 3))
    x_next = x + u @ B.T + rng.normal(size=(n, 2)) * [0.1, 0.04]
    g = stage_cost(x, u, *PiceConfig().cost_matrices())
    return SampleSet(np.zeros(n, np.int8), x, u, g, x_next)


def calibrated_online(**changes) -> OnlineConfig:
    """The calibrated preset's online rules (accumulated data, re-activation), here without
    its target box unless given."""
    online = load_tuner_config(preset="calibrated").online_config()
    return dataclasses.replace(online, **{"target_box": None, **changes})


def relative_error(a, b) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def assert_feasible(H, radius):
    assert np.allclose(H, H.T)
    assert min_eigenvalue(H) >= EIG_TOL
    assert np.linalg.norm(H) <= radius


# --- quadratic basis ---------------------------------------------------------------------


def test_features_reproduce_quadratic_form_and_frobenius_norm():
    rng = np.random.default_rng(0)
    M = rng.normal(size=(5, 5))
    H = M + M.T
    w = matrix_to_weights(H)
    z = rng.normal(size=(7, 5))
    phi = quadratic_features(z)
    assert w.shape == (n_features(5),) == (15,)
    assert phi.shape == (7, 15)
    np.testing.assert_allclose(phi @ w, quadratic_value(H, z), rtol=1e-12)
    np.testing.assert_allclose(quadratic_features(z[0]) @ w, z[0] @ H @ z[0], rtol=1e-12)
    np.testing.assert_allclose(weights_to_matrix(w, 5), H, atol=1e-15)
    assert np.linalg.norm(w) == pytest.approx(np.linalg.norm(H), rel=1e-14)


# --- projections (items b, c) ---------------------------------------------------------------


def random_symmetric(rng, scale):
    M = rng.normal(size=(5, 5)) * scale
    return M + M.T


@pytest.mark.parametrize("scale", [0.1, 1.0, 30.0, 100.0])
def test_projections_are_feasible_and_dykstra_agrees(scale):
    rng = np.random.default_rng(int(scale * 10))
    for _ in range(10):
        H = random_symmetric(rng, scale)
        exact = project_psd_ball(H, 100.0)
        dykstra = dykstra_projection(H, 100.0)
        assert_feasible(exact, 100.0)
        assert_feasible(dykstra, 100.0)
        assert np.linalg.norm(exact - dykstra) <= 1e-3


@pytest.mark.parametrize(("scale", "ball_active"), [(1.0, False), (80.0, True)])
def test_composite_projection_is_the_nearest_feasible_point(scale, ball_active):
    """Optimality condition of a projection: <H - P, Y - P> <= 0 for feasible Y."""
    rng = np.random.default_rng(1)
    H = random_symmetric(rng, scale)
    P = project_psd_ball(H, 100.0)
    assert (np.linalg.norm(P) == pytest.approx(100.0)) == ball_active
    for _ in range(200):
        Y = project_psd_ball(random_symmetric(rng, scale), 100.0)
        assert np.sum((H - P) * (Y - P)) <= 1e-9 * scale**2


# --- policy improvement ------------------------------------------------------------------


def box_qp_oracle(H, x, low=-1.0, high=1.0):
    """Minimum of [x;u]'H[x;u] over the box by enumerating the 27 faces (3 inputs)."""
    Huu, Hux = H[2:, 2:], H[2:, :2]
    best = np.inf
    for pattern in itertools.product((low, None, high), repeat=3):
        fixed = np.array([p is not None for p in pattern])
        u = np.array([p if p is not None else 0.0 for p in pattern], dtype=float)
        free = ~fixed
        if free.any():
            rhs = -(Hux[free] @ x + Huu[np.ix_(free, fixed)] @ u[fixed])
            u[free] = np.linalg.lstsq(Huu[np.ix_(free, free)], rhs, rcond=None)[0]
        if np.all(u >= low - 1e-12) and np.all(u <= high + 1e-12):
            best = min(best, quadratic_value(H, np.concatenate([x, u])))
    return best


def test_greedy_qp_matches_enumeration_including_singular_h_uu():
    rng = np.random.default_rng(2)
    for rank in (5, 4, 3):  # rank < 5 gives singular H_uu for some draws
        M = rng.normal(size=(5, rank))
        H = M @ M.T
        policy = GreedyPolicy(H, n_x=2)
        xs = rng.uniform(-3.0, 3.0, (40, 2))
        us = policy.batch(xs)
        assert np.all(np.abs(us) <= 1.0)
        for x, u in zip(xs, us, strict=True):
            value = quadratic_value(H, np.concatenate([x, u]))
            assert value <= box_qp_oracle(H, x) + 1e-7 * (1 + abs(value))
            u_single = policy(x)
            assert quadratic_value(H, np.concatenate([x, u_single])) == pytest.approx(
                value, rel=1e-6, abs=1e-9)
        assert policy.fallback_count == 0


def test_gain_is_undefined_once_h_uu_is_singular():
    rng = np.random.default_rng(3)
    M = rng.normal(size=(5, 2))
    H = M @ M.T  # PSD, H_uu of rank 2: the unconstrained minimiser is not unique
    policy = GreedyPolicy(H, n_x=2)
    assert np.isnan(policy.gain).all()
    for x in rng.uniform(-3.0, 3.0, (10, 2)):  # the box QP still has an answer
        value = quadratic_value(H, np.concatenate([x, policy(x)]))
        assert value <= box_qp_oracle(H, x) + 1e-7 * (1 + abs(value))
    # A positive definite H_uu keeps the exact gain.
    H = H + np.diag([0.0, 0.0, 1e-3, 1e-3, 1e-3])
    np.testing.assert_allclose(GreedyPolicy(H, n_x=2).gain,
                               -np.linalg.solve(H[2:, 2:], H[2:, :2]), rtol=1e-12)


def test_policy_refuses_non_finite_state():
    policy = GreedyPolicy(np.eye(5), n_x=2)
    with pytest.raises(ValueError, match="non-finite"):
        policy(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="non-finite"):
        policy.batch(np.array([[0.0, 0.0], [np.inf, 0.0]]))


# --- offline PICE on the LQ check (items a, b, e) -------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_offline_exact_recovers_discounted_lqr_gain(seed):
    A, B = lq_system(seed)
    K_star, H_star = discounted_lqr(A, B, R_S, R_A_LQ, ALPHA)
    data = lq_samples(A, B, R_A_LQ, 300, seed=100 + seed)
    # Precondition of the check: the box is inactive on every next state.
    assert np.max(np.abs(data.x_next @ K_star.T)) < 0.9

    result = train_offline(data, initial_H=None, config=LQ_CONFIG)

    assert result.converged
    assert relative_error(result.policy.gain, K_star) < 0.05
    assert relative_error(result.H, H_star) < 0.05
    # The QP solver returns the unconstrained linear action where the box is inactive.
    small_x = data.x_next[:50]
    np.testing.assert_allclose(result.policy.batch(small_x), small_x @ result.policy.gain.T,
                               atol=1e-7)
    np.testing.assert_allclose(result.policy(small_x[0]), result.policy.gain @ small_x[0],
                               atol=1e-7)
    for info in result.infos:
        assert info.min_eig >= EIG_TOL and info.norm <= LQ_CONFIG.delta
    assert_feasible(result.H, LQ_CONFIG.delta)


def test_paper_schedule_stays_feasible_but_is_worse_than_exact():
    A, B = lq_system(0)
    K_star, _ = discounted_lqr(A, B, R_S, R_A_LQ, ALPHA)
    data = lq_samples(A, B, R_A_LQ, 300, seed=100)
    exact = train_offline(data, config=LQ_CONFIG)
    paper_config = PiceConfig(r_a_diag=(0.01, 0.01, 0.01), evaluation="paper",
                              max_offline_iterations=10)
    paper = train_offline(data, config=paper_config)

    assert all(info.method == "paper" for info in paper.infos)
    for info in paper.infos:
        assert info.min_eig >= EIG_TOL and info.norm <= paper_config.delta
    assert_feasible(paper.H, paper_config.delta)
    exact_error = relative_error(exact.policy.gain, K_star)
    paper_error = relative_error(paper.policy.gain, K_star)
    assert exact_error < 1e-4
    assert paper_error > 0.05
    assert paper_error > 100 * exact_error


def test_paper_schedule_with_dykstra_projection_is_feasible():
    data = saturating_samples(40, seed=3)
    config = PiceConfig(evaluation="paper", paper_projection="dykstra",
                        paper_inner_iterations=20)
    H, info = evaluate_policy(data, make_policy(np.eye(5), config), config)
    assert info.method == "paper" and info.iterations == 20
    assert_feasible(H, config.delta)


def test_an_action_that_never_varied_gets_zero_weight_and_the_rest_solves_lstd():
    """Rank-deficient features: the orthogonal form keeps lstsq's minimum-norm answer."""
    A, B = lq_system(0)
    data = lq_samples(A, B, R_A_LQ, 40, seed=100)
    data = SampleSet(data.phase, data.x, data.u * [1.0, 1.0, 0.0], data.g, data.x_next)
    policy = make_policy(np.eye(5), LQ_CONFIG)  # u' = 0: u_2 is zero in every z and z'
    system = build_lstd(data, policy, ALPHA)
    assert system.A_orth.shape == (10, 15)  # the 5 monomials with u_2 vanish
    H, info = evaluate_policy(data, policy, LQ_CONFIG)
    assert info.method == "lstsq"
    assert np.abs(H[4]).max() <= 1e-12  # no weight where the data say nothing
    r = matrix_to_weights(H)
    assert np.linalg.norm(system.A @ r - system.b) <= 1e-12 * np.linalg.norm(system.b)
    r_normal = np.linalg.lstsq(system.A, system.b, rcond=None)[0]
    assert np.linalg.norm(r - r_normal) <= 1e-9 * np.linalg.norm(r)  # the same solution


# --- constrained evaluation (item b) -------------------------------------------------------


def test_infeasible_lstd_goes_to_certified_interior_point_solution():
    data = saturating_samples(105, seed=0)
    config = PiceConfig()
    system = build_lstd(data, make_policy(np.eye(5), config), config.alpha)
    unconstrained = np.linalg.lstsq(system.A, system.b, rcond=None)[0]
    assert min_eigenvalue(weights_to_matrix(unconstrained, 5)) < -1e-6  # the fallback is needed

    H, info = solve_projected_bellman(system, 5, config)

    assert info.method == "ipm"
    assert_feasible(H, config.delta)
    assert info.gap < 1e-10
    # Optimality over E: no feasible point (here: projected gradient steps from the
    # solution, and projections of random points) has a smaller objective.
    def objective(M):
        return 0.5 * np.sum((system.A @ matrix_to_weights(M) - system.b) ** 2)
    r = matrix_to_weights(H)
    grad = system.A.T @ (system.A @ r - system.b)
    rng = np.random.default_rng(0)
    for step in (1e-3, 1e-1, 1.0, 10.0):
        trial = project_psd_ball(weights_to_matrix(r - step * grad, 5), config.delta)
        assert objective(trial) >= objective(H) - info.gap - 1e-15
    for _ in range(50):
        trial = project_psd_ball(H + 0.01 * random_symmetric(rng, 1.0), config.delta)
        assert objective(trial) >= objective(H) - info.gap - 1e-15


def test_interior_point_certifies_an_inactive_ball_of_any_radius():
    # The ball is inactive at both radii (the PSD-only minimiser has norm ~10), so the
    # minimiser and its certificate must not depend on it; a stopping test that scaled
    # with the radius sent every delta = 1e6 solve to the ADMM fallback.
    data = saturating_samples(105, seed=0)
    answers = {}
    for delta in (100.0, 1e6):
        config = PiceConfig(delta=delta)
        system = build_lstd(data, make_policy(np.eye(5), config), config.alpha)
        H, info = solve_projected_bellman(system, 5, config)
        assert info.method == "ipm" and info.gap < 1e-10
        answers[delta] = H
    np.testing.assert_allclose(answers[1e6], answers[100.0], atol=1e-9)


def projected_gradient_residual(system, H, radius):
    """||r - Proj_E(r - t grad)|| / ||r||: zero exactly at a minimiser over E."""
    r = matrix_to_weights(H)
    grad = system.A.T @ (system.A @ r - system.b)
    step = 1.0 / np.linalg.norm(system.A, 2) ** 2
    moved = matrix_to_weights(project_psd_ball(weights_to_matrix(r - step * grad, 5), radius))
    return np.linalg.norm(moved - r) / np.linalg.norm(r)


def test_active_ball_is_solved_through_its_multiplier():
    data = saturating_samples(105, seed=0)
    config = PiceConfig(delta=0.5)  # far below the PSD-only minimiser's norm
    system = build_lstd(data, make_policy(0.1 * np.eye(5), config), config.alpha)

    H, info = solve_projected_bellman(system, 5, config)

    assert info.method == "ipm" and info.gap < 1e-10
    assert_feasible(H, config.delta)
    assert np.linalg.norm(H) == pytest.approx(config.delta, rel=1e-6)
    assert projected_gradient_residual(system, H, config.delta) < 1e-6


def test_admm_fallback_when_the_interior_point_method_is_cut_short(monkeypatch):
    import pice_tuner.solvers as solvers

    monkeypatch.setattr(solvers, "_IPM_MAX_ITER", 1)
    data = saturating_samples(105, seed=0)
    for delta in (100.0, 0.5):
        config = PiceConfig(delta=delta)
        system = build_lstd(data, make_policy(0.1 * np.eye(5), config), config.alpha)
        H, info = solve_projected_bellman(system, 5, config)
        assert info.method == "admm" and np.isnan(info.gap)
        assert_feasible(H, delta)
        assert projected_gradient_residual(system, H, delta) < 1e-4


def test_offline_on_saturating_data_keeps_every_iterate_feasible():
    result = train_offline(saturating_samples(105, seed=1),
                           config=PiceConfig(max_offline_iterations=15))
    assert {info.method for info in result.infos} & {"ipm", "admm"}
    for info in result.infos:
        assert info.min_eig >= EIG_TOL and info.norm <= 100.0
    assert_feasible(result.H, 100.0)


# --- offline convergence on 105 samples (item d) -------------------------------------------


def test_offline_on_105_noisy_samples_converges_by_eps_a():
    A, B = lq_system(1)
    data = lq_samples(A, B, R_A_LQ, 105, seed=7, noise=1e-3)
    result = train_offline(data, config=LQ_CONFIG)

    assert result.converged
    assert result.iterations <= 20
    d = result.distances
    assert d.shape == result.iteration_times.shape == (result.iterations,)
    assert d[-1] <= LQ_CONFIG.eps_a
    tail = d[-3:]
    assert np.all(np.diff(tail) < 0)  # the last steps contract
    assert np.all(result.iteration_times > 0)


# --- non-finite samples (item f) ---------------------------------------------------------


def test_non_finite_samples_are_dropped_counted_and_never_reach_a_b():
    A, B = lq_system(2)
    clean = lq_samples(A, B, R_A_LQ, 120, seed=11)
    bad_rows = SampleSet(
        phase=np.zeros(5, np.int8),
        x=np.array([[np.nan, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [np.inf, 1.0]]),
        u=np.array([[0.0] * 3, [np.nan, 0, 0], [0.0] * 3, [0.0] * 3, [0.0] * 3]),
        g=np.array([0.0, 0.0, np.nan, 0.0, 0.0]),
        x_next=np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, -np.inf], [0.0, 0.0]]),
    )
    # Interleave the bad rows with the clean ones.
    dirty = clean.concatenate(bad_rows).select(np.r_[0:60, 120:125, 60:120])
    filtered, n_dropped = dirty.filter_valid()
    assert n_dropped == 5 and len(filtered) == 120

    policy = make_policy(np.eye(5), LQ_CONFIG)
    sys_clean = build_lstd(clean, policy, ALPHA)
    sys_dirty = build_lstd(dirty, policy, ALPHA)
    assert sys_dirty.n_dropped == 5 and sys_dirty.n_used == 120
    assert np.all(np.isfinite(sys_dirty.A)) and np.all(np.isfinite(sys_dirty.b))
    np.testing.assert_allclose(sys_dirty.A, sys_clean.A, rtol=1e-12, atol=1e-15)

    result_clean = train_offline(clean, config=LQ_CONFIG)
    result_dirty = train_offline(dirty, config=LQ_CONFIG)
    assert result_dirty.n_dropped == 5 and result_clean.n_dropped == 0
    assert result_dirty.infos[0].n_dropped == 0  # filtered once, before the loop
    np.testing.assert_allclose(result_dirty.H, result_clean.H, rtol=1e-10, atol=1e-12)

    _, info = evaluate_policy(dirty, policy, LQ_CONFIG)
    assert info.n_dropped == 5


# --- early stopping and online PICE (item g) -----------------------------------------------


def test_early_stop_on_negative_slope():
    costs = 1.0 - 0.05 * np.arange(15) + 0.01 * np.random.default_rng(0).normal(size=15)
    decision = early_stop_test(costs)
    assert decision.stop and decision.reason == "slope"
    assert decision.ci_high < 0 and decision.slope == pytest.approx(-0.05, abs=0.005)


def test_no_early_stop_on_flat_noisy_costs():
    costs = 0.5 + 0.1 * np.random.default_rng(1).normal(size=15)
    decision = early_stop_test(costs)
    assert not decision.stop and decision.reason is None
    assert decision.ci_low < 0 < decision.ci_high


def test_early_stop_on_mean_below_eps_b():
    costs = 0.02 + 0.005 * np.random.default_rng(2).random(15)  # flat but small
    decision = early_stop_test(costs)
    assert decision.stop and decision.reason == "mean"
    assert decision.mean_cost < EPS_B


def test_early_stop_slope_test_is_skipped_after_a_reset_and_ignores_nan():
    costs = 1.0 - 0.05 * np.arange(15)
    assert not early_stop_test(costs, reset_in_window=True).stop
    with_nan = costs.copy()
    with_nan[3] = np.nan
    decision = early_stop_test(with_nan)
    assert decision.stop and decision.n == 14


def integrator_plant(seed):
    """A slowly decaying plant that a good policy regulates much faster."""
    rng = np.random.default_rng(seed)
    return np.array([[1.0, 0.1], [0.0, 0.95]]), 0.3 * rng.normal(size=(2, 3))


def discounted_cost(policy, A, B, x0s, horizon=40):
    R_s, R_a = PiceConfig().cost_matrices()
    total = 0.0
    for x0 in x0s:
        x = np.array(x0, dtype=float)
        for k in range(horizon):
            u = policy(x)
            total += ALPHA**k * float(stage_cost(x, u, R_s, R_a))
            x = A @ x + B @ u
    return total / len(x0s)


def test_online_pice_improves_the_policy_and_stops_early():
    # With this seed the random initial policy is poor and its cost does not
    # trend down, so the first batch does not stop learning; with some other
    # seeds the state decays under the initial policy and the slope test stops
    # learning at once, as the seed's rule says it should.
    seed = 0
    A, B = integrator_plant(seed)
    rng = np.random.default_rng(seed)
    M = rng.normal(size=(5, 5))
    learner = OnlinePice(PiceConfig(), calibrated_online(exploration_sd=0.2), phase=2,
                         initial_H=M @ M.T, seed=seed)
    x0s = [[0.8, 0.5], [-0.6, 0.7], [0.5, -0.8]]
    cost_before = discounted_cost(learner.policy, A, B, x0s)

    x = np.array([0.8, -0.5])
    for _ in range(8 * 15):
        u = learner.act(x)
        x_next = A @ x + B @ u + rng.normal(0.0, 0.02, 2)
        learner.record(x, u, x_next)
        x = x_next
        if not learner.learning:
            break

    kinds = [event.kind for event in learner.events]
    assert "update" in kinds and kinds[-1] == "stop"
    assert len(learner.samples) % 15 == 0 and len(learner.samples) <= 8 * 15
    assert np.all(learner.samples.phase == 2)
    cost_after = discounted_cost(learner.policy, A, B, x0s)
    assert cost_after < 0.5 * cost_before
    for event in learner.events:
        if event.kind == "update":
            assert event.info.min_eig >= EIG_TOL and event.info.norm <= 100.0


def test_online_pice_keeps_policy_when_stopped_and_reactivates_on_high_cost():
    learner = OnlinePice(PiceConfig(), calibrated_online(exploration_sd=0.0))
    small = np.array([0.01, 0.01])
    for _ in range(15):
        learner.record(small, np.zeros(3), small)  # cost far below eps_b
    assert not learner.learning and learner.events[-1].kind == "stop"
    H_stopped = learner.H.copy()
    assert np.array_equal(learner.act(small), learner.policy(small))  # no exploration

    large = np.array([1.0, 1.0])  # g = 1.5 > 4 eps_b
    events = [learner.record(large, np.zeros(3), large) for _ in range(15)]
    assert np.array_equal(learner.H, H_stopped)
    assert events[-1] is not None and events[-1].kind == "reactivate"
    assert learner.learning
    # A fresh batch starts: the next update comes 15 samples later.
    later = [learner.record(large, np.zeros(3), large) for _ in range(15)]
    assert all(e is None for e in later[:-1]) and later[-1].kind == "update"


def test_seed_online_pice_evaluates_on_the_batch_and_stays_stopped():
    # The seed's Algorithm 2 (the default OnlineConfig): each update evaluates the batch
    # it completes, and after an early stop the policy stays.
    rng = np.random.default_rng(4)
    learner = OnlinePice(PiceConfig(), OnlineConfig(), offline=saturating_samples(30, seed=4))
    update = None
    while update is None or update.kind != "update":
        x = rng.uniform(-1.0, 1.0, 2)
        update = learner.record(x, rng.uniform(-1.0, 1.0, 3), 0.5 * x)
    assert update.info.n_used == 15  # the batch only, not the offline set and earlier batches
    small = np.array([0.01, 0.01])
    while learner.learning:
        learner.record(small, np.zeros(3), small)
    large = np.array([1.0, 1.0])  # far above any re-activation threshold
    assert all(learner.record(large, np.zeros(3), large) is None for _ in range(45))
    assert not learner.learning


def test_online_pice_reactivates_a_cheap_phase_parked_off_target_and_updates_first():
    # A duration error of 3.5 % of the cycle (0.146 scaled) is outside the 3 % target
    # (0.125) but costs 0.011, a quarter of eps_b: the cost rules alone stop and stay stopped.
    box = (1.5 / 8.0, 0.03 / 0.24)
    parked = np.array([0.0, 0.035 / 0.24])
    for target_box, expect_reactivation in ((None, False), (box, True)):
        learner = OnlinePice(PiceConfig(), calibrated_online(exploration_sd=0.0, target_box=target_box))
        events = [learner.record(parked, np.zeros(3), parked) for _ in range(15)]
        assert events[-1].kind == "stop" and not learner.learning
        events = [learner.record(parked, np.zeros(3), parked) for _ in range(30)]
        kinds = [e.kind for e in events if e is not None]
        if not expect_reactivation:
            assert kinds == [] and not learner.learning
            continue
        # Ten off-target updates after the stop resume learning ...
        assert events[9] is not None and events[9].kind == "reactivate"
        assert all(e is None for e in events[:9])
        # ... and the next batch updates the policy although its cost would stop it.
        assert events[24].kind == "update" and events[24].decision.stop
        assert learner.learning


def test_online_pice_stays_stopped_while_enough_updates_are_on_target():
    box = (1.5 / 8.0, 0.03 / 0.24)
    learner = OnlinePice(PiceConfig(), calibrated_online(exploration_sd=0.0, target_box=box))
    inside, outside = np.array([0.05, 0.05]), np.array([0.0, 0.2])
    for _ in range(15):
        learner.record(inside, np.zeros(3), inside)
    assert not learner.learning
    # Two of every ten off target: 8 of 10 still holds, as in the success rule.
    for k in range(40):
        state = outside if k % 5 == 0 else inside
        assert learner.record(inside, np.zeros(3), state) is None
    assert not learner.learning
    # A third one in the window resumes learning.
    learner.record(inside, np.zeros(3), outside)
    learner.record(inside, np.zeros(3), outside)
    assert learner.learning and learner.events[-1].kind == "reactivate"


@pytest.mark.parametrize("update_check", ["none", "model"])
def test_online_nan_sample_is_logged_but_not_used(update_check):
    learner = OnlinePice(PiceConfig(), calibrated_online(exploration_sd=0.0, update_check=update_check))
    rng = np.random.default_rng(3)
    for k in range(15):
        x = rng.uniform(-1, 1, 2)
        x_next = np.array([np.nan, 0.0]) if k == 4 else rng.uniform(-1, 1, 2)
        event = learner.record(x, rng.uniform(-1, 1, 3), x_next)
    assert event.info.n_dropped == 1 and event.info.n_used == 14
    # Random transitions: the linear model fitted to the 14 finite ones (the NaN one never
    # reaches it) rates the update worse than u = 0, so the check keeps u = 0.
    assert event.kind == ("update" if update_check == "none" else "refused")
    assert np.isfinite(learner.H).all() and len(learner.samples.x) == 15


# --- samples file (item h) ---------------------------------------------------------------


def test_sampleset_round_trip(tmp_path):
    rng = np.random.default_rng(4)
    records = [Sample(k % 4, rng.normal(size=2), rng.uniform(-1, 1, 3), float(rng.random()),
                      rng.normal(size=2)) for k in range(9)]
    meta = {"subject": "TF1", "task": "treadmill 0.6 m/s", "scaling": [8.0, 0.24],
            "created_by": "test"}
    samples = SampleSet.from_samples(records, meta=meta)
    path = tmp_path / "phase.npz"
    samples.save(path)
    loaded = SampleSet.load(path)

    for name in ("phase", "x", "u", "g", "x_next"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(samples, name))
    assert loaded.phase.dtype == np.int8
    assert loaded.meta == {"format": "pice-samples/1", **meta}
    assert loaded.sample(3).phase == 3 and len(loaded.for_phase(1)) == 2


def write_npz(path, **overrides):
    arrays = {"phase": np.zeros(4, np.int8), "x": np.zeros((4, 2)), "u": np.zeros((4, 3)),
              "g": np.zeros(4), "x_next": np.zeros((4, 2)), "meta": np.array("{}")}
    arrays.update(overrides)
    np.savez(path, **arrays)


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ({"u": np.zeros((4, 2))}, "array 'u' has shape"),
        ({"x_next": np.zeros((3, 2))}, "array 'x_next' has shape"),
        ({"g": np.zeros((4, 1))}, "array 'g' has shape"),
        ({"x": np.array([[0.0, 0.0], [np.nan, 0.0], [0.0, 0.0], [0.0, 0.0]])}, "array 'x'"),
        ({"phase": np.full(4, 7, np.int8)}, "array 'phase'"),
        ({"meta": np.array("[1, 2]")}, "array 'meta'"),
    ],
)
def test_malformed_sample_file_is_refused_naming_the_array(tmp_path, override, message):
    path = tmp_path / "bad.npz"
    write_npz(path, **override)
    with pytest.raises(ValueError, match=message):
        SampleSet.load(path)


def test_non_finite_samples_load_only_on_request(tmp_path):
    path = tmp_path / "nan.npz"
    write_npz(path, g=np.array([0.0, np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match="array 'g' has 1 non-finite row"):
        SampleSet.load(path)
    loaded = SampleSet.load(path, allow_nonfinite=True)
    assert loaded.filter_valid()[1] == 1
    with pytest.raises(ValueError, match="array 'g'"):
        loaded.save(tmp_path / "again.npz")
