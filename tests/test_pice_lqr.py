"""PICE against the box-constrained optimum on a handful of the seeded LQ systems.

The systems, their optimum (long-horizon MPC with the true model) and the
scores are those of benchmarks/pice_lqr.py, which runs 60 of them; here a few
that cover an inactive box with R_a = 1e-5 and 1e-2, an active box with and
without process noise, one that cycles, the seed preset's 2-cycle (system 20),
and one whose near-cycle the calibrated cycle_tol ends in time (system 36);
the secant option on a slow convergence (system 51); the final model check on
a fixed point whose closed loop diverges (system 135); its online counterpart,
the update check, on a sampled evaluation that makes the policy worse (system
185), and the offline retraining after a refused update (system 69); the
evaluation's round-off where H_uu's smallest eigenvalue is R_a (system 289);
and Fig. 4a's scoring of each solver against a fitted linear model, on four
noise-free systems as phases.
"""

from __future__ import annotations

import dataclasses
from functools import cache

import numpy as np
import pytest
from pice_tuner.config import load_tuner_config
from pice_tuner.lq_check import LqSystem, fitted_model, make_system, run_online
from pice_tuner.online import OnlineConfig
from pice_tuner.pice import OnlinePice, model_cost, train_offline
from pice_tuner.qfunction import matrix_to_weights
from pice_tuner.solvers import build_lstd, evaluate_policy, initial_matrix, make_policy, project_feasible
from scipy.linalg import block_diag

from pice_tuner import offline

SYSTEMS = (1, 3, 6, 16, 44)
SLOW = 51  # inactive box, 1 % noise, 15 samples: plain iteration contracts by 0.63 a step
DIVERGING = 135  # inactive box, 5 % noise, 15 samples: a fixed point whose closed loop diverges
TINY_BOX = 185  # inactive box in a state box of 0.0145, noise-free: online exploration leaves it every step
NEAR_DEADBEAT = 289  # inactive box, noise-free, 15 samples, R_a 1e-5: H_uu's smallest eigenvalue is R_a


@cache
def system(index: int) -> LqSystem:
    return make_system(index)


def calibrated(system: LqSystem):
    """The calibrated preset's solver, with the system's R_a."""
    config = load_tuner_config(preset="calibrated").pice_config()
    return dataclasses.replace(config, r_a_diag=system.config.r_a_diag)


@pytest.mark.parametrize("index", SYSTEMS)
def test_calibrated_solver_ends_near_the_optimum(index):
    lq = system(index)
    result = train_offline(lq.samples, config=calibrated(lq))
    assert result.ended and result.iterations <= 10
    assert lq.closed_loop_cost(result.policy.batch) <= 1.1 * lq.optimal_cost
    if not lq.box_active and lq.noise == 0.0:
        assert lq.gain_error(result.policy) <= 1e-6
    # The cost floor keeps H - blkdiag(R_s, R_a) PSD, so H_uu >= R_a.
    floor = np.diag(lq.config.r_s_diag + lq.config.r_a_diag)
    assert np.linalg.eigvalsh(result.H - floor)[0] >= -1e-9


@pytest.mark.parametrize("preset", ["seed", "calibrated"])
def test_the_evaluation_keeps_its_digits_where_h_uu_is_nearly_singular(preset):
    """System 289: an error of 1e-9 in H moves the gain by 1e-9 / R_a; A = Phi' D squares it up."""
    lq = system(NEAR_DEADBEAT)
    config = dataclasses.replace(load_tuner_config(preset=preset).pice_config(), r_a_diag=lq.config.r_a_diag)
    R_s, R_a = config.cost_matrices()
    AB = np.hstack([lq.A, lq.B])
    Q_optimal = block_diag(R_s, R_a) + config.alpha * AB.T @ lq.P_lqr @ AB  # the LQR policy's Q
    assert np.linalg.eigvalsh(Q_optimal[2:, 2:])[0] == pytest.approx(R_a[0, 0], rel=1e-6)  # B has rank 2
    optimal = make_policy(Q_optimal, config)
    Q, info = evaluate_policy(lq.samples, optimal, config)
    assert info.method == "lstsq"
    # Solving A r = b itself: 1.5e-10 (seed) and 1.9e-10 (calibrated) relative.
    assert np.linalg.norm(Q - Q_optimal) <= 1e-11 * np.linalg.norm(Q_optimal)
    result = train_offline(lq.samples, config=config)
    assert result.converged and result.iterations <= 10
    assert lq.gain_error(result.policy) <= 1e-6  # the benchmark's goal; A r = b: 3.1e-6 / 7.6e-6
    # Why: cond(A) = cond(Phi' D) is about cond(Phi) cond(D); the orthogonal form's is cond(D).
    lstd = build_lstd(lq.samples, optimal, config.alpha)
    assert np.linalg.cond(lstd.A) > 1e7 > 100 * np.linalg.cond(lstd.A_orth)


def test_seed_schedule_misses_the_lqr_gain_where_the_box_is_inactive():
    lq = system(3)
    paper = train_offline(lq.samples, config=dataclasses.replace(lq.config, evaluation="paper"))
    assert paper.converged  # its steps vanish ...
    assert lq.gain_error(paper.policy) > 0.1  # ... far from the solution


def test_a_two_cycle_ends_in_its_cheaper_member():
    lq = system(20)  # the seed's solver, box active: settles into an exact 2-cycle
    members = [train_offline(lq.samples, config=dataclasses.replace(
        lq.config, cycle_rule="none", max_offline_iterations=k)) for k in (20, 21)]
    costs = [lq.closed_loop_cost(r.policy.batch) for r in members]
    assert np.linalg.norm(members[0].H - members[1].H) > 1e-3  # two different policies
    result = train_offline(lq.samples, config=lq.config)
    assert len(result.cycle) == 2 and not result.converged
    assert max(costs) > (1 + 1e-4) * min(costs)
    assert lq.closed_loop_cost(result.policy.batch) == pytest.approx(min(costs), rel=1e-5)


def test_the_calibrated_cycle_tolerance_ends_a_near_cycle_within_ten_iterations():
    lq = system(36)  # box active, noise-free, 15 samples: the iterates close in on a 2-cycle
    config = calibrated(lq)
    assert config.cycle_tol == 0.2
    result = train_offline(lq.samples, config=config)
    assert result.cycle and result.iterations <= 10
    assert lq.closed_loop_cost(result.policy.batch) <= 1.1 * lq.optimal_cost
    # The tolerance the preset had before (0.05) waits past the benchmark's 10 iterations.
    tighter = train_offline(lq.samples, config=dataclasses.replace(config, cycle_tol=0.05))
    assert tighter.iterations > 10


def _plain_iterates(lq: LqSystem, config, steps: int):
    """The seed's iteration written out: H_(i+1) = the evaluation of H_i's greedy policy."""
    clean, _ = lq.samples.filter_valid()
    H = initial_matrix(None, config)
    distances = []
    for _ in range(steps):
        Q, _ = evaluate_policy(clean, make_policy(H, config), config, warm_start=matrix_to_weights(H))
        distances.append(float(np.linalg.norm(Q - H)))
        H = Q
    return H, distances


@pytest.mark.parametrize("preset", ["seed", "calibrated"])
def test_without_acceleration_the_iteration_is_the_plain_one_bit_for_bit(preset):
    lq = system(SLOW)
    config = load_tuner_config(preset=preset).pice_config()
    seed = load_tuner_config(preset="seed").pice_config()
    assert seed.acceleration == "none" and seed.final_check == "none"
    config = dataclasses.replace(config, r_a_diag=lq.config.r_a_diag, acceleration="none",
                                 final_check="none", cycle_rule="none", max_offline_iterations=12)
    result = train_offline(lq.samples, config=config)
    H, distances = _plain_iterates(lq, config, 12)
    assert result.distances.tolist() == distances  # exactly, no tolerance
    assert np.array_equal(result.H, H)
    assert result.extrapolations == 0 and result.returned_iterate is None


def test_the_secant_acceleration_ends_a_slow_steady_convergence_within_ten_iterations():
    lq = system(SLOW)
    assert calibrated(lq).acceleration == "secant"  # the calibrated preset's choice
    plain = train_offline(lq.samples, config=dataclasses.replace(calibrated(lq), acceleration="none"))
    ratios = plain.distances[1:] / plain.distances[:-1]
    assert plain.converged and plain.iterations > 10
    assert np.all((ratios[4:] > 0.5) & (ratios[4:] < 0.75)), ratios  # steady, slow
    accelerated = train_offline(lq.samples, config=dataclasses.replace(calibrated(lq), acceleration="secant"))
    assert accelerated.converged and accelerated.iterations <= 10
    assert accelerated.extrapolations >= 1 and accelerated.rejected_extrapolations == 0
    assert np.linalg.norm(accelerated.H - plain.H) <= 10 * lq.config.eps_a  # the same fixed point
    assert lq.closed_loop_cost(accelerated.policy.batch) <= 1.1 * lq.optimal_cost


def test_a_refused_secant_step_resumes_from_the_plain_point(monkeypatch):
    """The safeguard: an extrapolation whose residual does not drop is undone, one evaluation lost."""
    lq = system(SLOW)
    config = dataclasses.replace(calibrated(lq), acceleration="secant")
    plain = train_offline(lq.samples, config=dataclasses.replace(config, acceleration="none"))

    def overshoot(H_prev, H, TH, config):  # 50 residuals on: far past the fixed point
        return project_feasible(TH + 50.0 * (TH - H), config)

    monkeypatch.setattr(offline, "_secant_step", overshoot)
    result = train_offline(lq.samples, config=config)
    assert result.extrapolations >= 1
    assert result.rejected_extrapolations == result.extrapolations  # every one refused
    assert result.converged
    # Each refusal cost exactly one evaluation; otherwise the plain iterates, to round-off.
    assert result.iterations == plain.iterations + result.rejected_extrapolations
    assert np.linalg.norm(result.H - plain.H) <= 1e-9


def _discounted_radius(lq: LqSystem, A, B, policy) -> float:
    """sqrt(alpha) max |eig(A + B K)|: >= 1 where the gain's discounted cost is unbounded."""
    return float(np.sqrt(lq.config.alpha) * np.abs(np.linalg.eigvals(A + B @ policy.gain)).max())


def test_the_final_model_check_refuses_a_diverging_fixed_point():
    """System 135: 15 noisy samples for the 15 entries of H; training settles on a diverging policy."""
    lq = system(DIVERGING)
    assert not lq.box_active and lq.noise == 0.05 and len(lq.samples.x) == 15
    A_fit, B_fit = fitted_model(lq.samples)
    config = dataclasses.replace(calibrated(lq), final_check="none")
    last = train_offline(lq.samples, config=config)
    assert last.converged  # a fixed point of the sampled evaluation, ...
    assert _discounted_radius(lq, lq.A, lq.B, last.policy) > 2.0  # ... whose true closed loop diverges
    assert _discounted_radius(lq, A_fit, B_fit, last.policy) > 2.0  # and the data's model says so
    assert lq.closed_loop_cost(last.policy.batch) > 1e4 * lq.optimal_cost
    checked = train_offline(lq.samples, config=dataclasses.replace(config, final_check="model"))
    assert checked.distances.tolist() == last.distances.tolist()  # the same iteration, ...
    assert checked.returned_iterate == 0  # ... but it keeps the start (u = 0) it made worse
    assert np.array_equal(checked.H, initial_matrix(None, config))
    assert model_cost(checked.policy, lq.samples, config) < 1e-3 * model_cost(last.policy, lq.samples, config)
    assert lq.closed_loop_cost(checked.policy.batch) < 1e-3 * lq.closed_loop_cost(last.policy.batch)


def _without_early_stop(online: OnlineConfig) -> OnlineConfig:
    """No early stop: eps_b is the plant's, and would stop these small systems' first batch."""
    return dataclasses.replace(online, eps_b=0.0, confidence=1.0 - 1e-12)


def _two_batches(lq: LqSystem, online: OnlineConfig, **changes: str) -> OnlinePice:
    """Online PICE on ``lq`` for two batches, with ``online`` changed by ``changes``."""
    learner = OnlinePice(calibrated(lq), dataclasses.replace(online, **changes), seed=lq.index)
    run_online(lq, learner, 2 * online.batch_size)
    return learner


def _calibrated_online_choosing(option: str, calibrated: str, seed: str) -> OnlineConfig:
    """The calibrated preset's online settings without the early stop, once its ``option`` is
    ``calibrated`` and the seed preset's is ``seed`` (each preset's choice)."""
    tuner = load_tuner_config(preset="calibrated")
    assert getattr(tuner.online_config(), option) == calibrated
    assert getattr(load_tuner_config(preset="seed").online_config(), option) == seed
    return _without_early_stop(tuner.online_config())


def test_the_online_update_check_refuses_an_update_the_data_rate_worse():
    """System 185 online: the second update's sampled evaluation (cond ~1e9) makes the policy 1e3x worse."""
    lq = system(TINY_BOX)
    online = _calibrated_online_choosing("update_check", calibrated="model", seed="none")

    unchecked = _two_batches(lq, online, update_check="none")
    assert [e.kind for e in unchecked.events] == ["update", "update"]
    assert lq.closed_loop_cost(unchecked.policy.batch) > 1e3 * lq.optimal_cost
    checked = _two_batches(lq, online, update_check="model")
    assert [e.kind for e in checked.events] == ["update", "refused"]  # same data, same first update
    first = OnlinePice(calibrated(lq), dataclasses.replace(online, update_check="none"), seed=lq.index)
    run_online(lq, first, online.batch_size)
    assert np.array_equal(checked.H, first.H)  # the refused update left the policy in force
    assert lq.closed_loop_cost(checked.policy.batch) <= 1.2 * lq.optimal_cost
    # The data's model (noise-free here: the truth) is what refused it.
    data, config = checked.samples, calibrated(lq)
    assert model_cost(unchecked.policy, data, config) > 100 * model_cost(checked.policy, data, config)


STALLED = 69  # inactive box, 5 % noise: after the first online update every improvement is refused


def test_after_a_refused_update_the_calibrated_preset_retrains_on_the_same_data():
    """System 69 online: the second update is refused; keeping the policy stalls at 1.66x the optimum."""
    lq = system(STALLED)
    online = _calibrated_online_choosing("refused_update", calibrated="retrain", seed="keep")

    kept = _two_batches(lq, online, refused_update="keep")
    retrained = _two_batches(lq, online, refused_update="retrain")
    assert [e.kind for e in kept.events] == ["update", "refused"]
    assert lq.closed_loop_cost(kept.policy.batch) > 1.5 * lq.optimal_cost
    # Same data and first update; the refused second one is replaced by offline PICE on the data.
    assert [e.kind for e in retrained.events] == ["update", "update"]
    assert lq.closed_loop_cost(retrained.policy.batch) < 1.15 * lq.optimal_cost
    data, config = retrained.samples, calibrated(lq)
    assert np.array_equal(data.x, kept.samples.x)
    assert model_cost(retrained.policy, data, config) <= model_cost(kept.policy, data, config)


def test_fig4a_scores_each_solver_against_the_fitted_model_per_phase():
    """The offline-convergence experiment's explanation, on four noise-free LQ systems as its phases.

    Noise-free, the least-squares model of each phase's data is the true system, so the
    experiment's error against it must be the benchmark's error against the truth.
    """
    from knee_fsm_ic.impedance import PHASE_NAMES
    from kneesim.experiments.suite import _solver_comparison, _solver_notes
    from pice_tuner.samples import SampleSet

    # 15 samples each, R_a 1e-5 as in both presets; the box inactive on three, active on one.
    lqs = [system(i) for i in (1, 37, 73, 0)]
    parts = [lq.samples for lq in lqs]
    data = SampleSet(np.concatenate([np.full(len(s.x), p, np.int8) for p, s in enumerate(parts)]),
                     *(np.concatenate([getattr(s, f) for s in parts]) for f in ("x", "u", "g", "x_next")),
                     meta={"subject": "LQ"})
    rows = _solver_comparison([(0, {"data": data})], max(len(s.x) for s in parts))
    solvers = ("paper schedule", "seed preset", "calibrated preset")
    assert [(r["phase"], r["solver"]) for r in rows] == [(p, s) for p in PHASE_NAMES for s in solvers]
    for lq, name in zip(lqs, PHASE_NAMES, strict=True):
        mine = {r["solver"]: r for r in rows if r["phase"] == name}
        for label in ("seed preset", "calibrated preset"):
            assert mine[label]["model_cost_ratio"] >= 1.0 - 1e-6
            if not lq.box_active:
                preset = "seed" if label == "seed preset" else "calibrated"
                result = train_offline(lq.samples, config=load_tuner_config(preset=preset).pice_config())
                assert mine[label]["iterations"] == result.iterations
                assert mine[label]["model_gain_error"] == pytest.approx(lq.gain_error(result.policy), abs=1e-7)
                assert mine[label]["model_cost_ratio"] <= 1.0 + 1e-4
        if not lq.box_active:  # the benchmark's goal, met by the calibrated solver
            assert mine["calibrated preset"]["model_gain_error"] <= 1e-6
            # The seed's schedule ends far from the gain (its steps vanish first).
            assert mine["paper schedule"]["model_gain_error"] > 0.1
    notes = _solver_notes(rows)
    for name in PHASE_NAMES:
        line = next(n for n in notes if n.startswith(f"{name}, medians over data sets:"))
        assert all(f"{label} " in line for label in solvers) and "gain error" in line



def test_weighting_down_clipped_next_actions_ends_an_alternation_across_an_active_set_switch():
    """System 118 (135 noise-free samples, box active): the fit of the saturating policies' Q bends."""
    lq = system(118)
    config = calibrated(lq)
    assert config.saturated_weight == 1.0  # not kept in the preset (notes/readme_issue20.md)
    every_sample = train_offline(lq.samples, config=config)
    assert every_sample.iterations > 10
    unclipped = train_offline(lq.samples, config=dataclasses.replace(config, saturated_weight=0.0))
    assert unclipped.ended and unclipped.iterations <= 10
    assert lq.closed_loop_cost(unclipped.policy.batch) <= 1.01 * lq.optimal_cost
    fitted = [info.n_used for info in unclipped.infos]
    assert min(fitted) < len(lq.samples) and min(fitted) >= 2 * 15  # dropped, with >= 2x the unknowns left
    # Too few unclipped next actions (15 samples): every sample is fitted.
    few = system(SYSTEMS[0])
    assert len(few.samples) == 15
    policy = make_policy(np.diag([1.0, 1.0, 1e-3, 1e-3, 1e-3]) + 0.5, config)
    assert build_lstd(few.samples, policy, config.alpha, saturated_weight=0.0).n_used == 15
