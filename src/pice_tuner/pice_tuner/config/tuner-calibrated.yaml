# PICE impedance tuner, preset "calibrated": the project's changes to the seed's method
# (tuner.yaml), each with the measurement behind it (`kneesim tune --preset calibrated`).
# Everything not commented as a deviation is the seed preset's value.

pice:
  alpha: 0.9                       # discount (lab's code)
  delta: 100.0                     # radius of the Frobenius ball of eq. 21 (lab's code)
  r_s_diag: [1.0, 0.5]             # R_s on scaled states (pinned by eps_b = 0.043)
  r_a_diag: [1.0e-5, 1.0e-5, 1.0e-5]  # R_a on normalised actions (lab's code default; unconfirmed)
  eps_a: 1.0e-4                    # offline tolerance on ||r_i - r_(i-1)|| (lab's code)
  max_offline_iterations: 50       # cap of Algorithm 1 (inferred)
  evaluation: exact                # exact (LSTD + certified constrained solve) | paper (eq. 20-22)
  cycle_rule: best
  # Deviations of the solver, measured by benchmarks/pice_lqr.py on 60 seeded 2x3 linear
  # systems (0-59) against their box-constrained optimum (synthetic, not the plant); each
  # figure is this preset with that one change undone, "ended" = converged or cycle
  # resolved within 10 iterations, "cost" = closed loop within 1.1x the optimum. This
  # preset (`benchmarks/pice_lqr.py --sets 0 60 120 180 240 300 --no-online`, the README's
  # table) on 0-59 / 60-119 / 120-179 / 180-239 / 240-299 / 300-359: ended 98 / 93 / 97 /
  # 95 / 95 / 97 %, cost 97 / 93 / 93 / 95 / 88 / 95 %. 60-119 was held out up to cycle_tol,
  # then looked at (the goal, ended >= 95 %, is missed there); 120-239 was seen by nobody
  # before acceleration, 240-359 by nobody before update_check: on 240-299 the cost goal
  # (>= 90 %) is missed. The gain-error goal (<= 1e-6) was missed there by system 289
  # (7.6e-6: H_uu's smallest eigenvalue is R_a = 1e-5, which turns round-off in H into gain
  # error) until the evaluation solved the LSTD equation in its orthogonal form
  # (pice_tuner.solvers.LstdSystem, both presets): max gain error 1.2e-9 / 1.7e-10 / 1.8e-10
  # / 1.7e-9 / 6.0e-9 / 4.1e-10 on the six sets, the shares above unchanged. The figures of
  # cost_floor, cycle_tol and cycle_estimate below were measured before acceleration was
  # added; with it, undoing each ends 82 %, 75 % and 98 % of 0-59 (cost 73 %, 95 %, 95 %).
  cost_floor: true                 # H - blkdiag(R_s, R_a) PSD, against H PSD (the seed's
                                   # E): ended 95 % / 82 %, cost 97 % / 75 %
  cycle_tol: 0.2                   # near-repeats end a cycle: ended 95 %, against 73 %
                                   # waiting for an exact repeat (cost 97 % either way).
                                   # The smallest of 0.05, 0.1, 0.15, 0.2, 0.3, 0.5, 0.7,
                                   # 1.0 that ends >= 95 % on systems 0-59: 0.05 ended
                                   # 90 %; 0.3 and above 97-98 % but cost 95 %, and 0.5
                                   # stops system 25 in a false early cycle at 13x the
                                   # optimum
  cycle_estimate: model            # a cycle's member by its cost on a linear model fitted to
                                   # the data: cost 97 %, against 93 % by the policy's own Q
  acceleration: secant             # a slow geometric convergence (each residual 0.3-0.9x the
                                   # last, along one direction) is extrapolated to its limit,
                                   # kept only if the residual there drops
                                   # (pice_tuner.offline.train_offline): ended 98 %, against
                                   # 95 % without (cost 97 % and max gain error 1.2e-9 either
                                   # way); chosen on systems 0-59 alone. Held out: 93 %
                                   # against 92 % on 60-119, 97 % / 95 % either way on
                                   # 120-179 / 180-239; fresh 240-299 / 300-359: 95 / 97 %
                                   # against 93 / 90 %
  final_check: model               # the policy returned is the cheapest one training evaluated
                                   # (its start included) on a linear model fitted to the data,
                                   # where it is cheaper than the last (pice_tuner.offline):
                                   # on 15 noisy samples, one per entry of H, LSTD can settle
                                   # on a diverging policy (system 135: 4.1e5x the optimum; the
                                   # start, u = 0, costs 18x). Chosen on systems 0-59: cost 97 %
                                   # either way, mean cost over the optimum 1.0183 against
                                   # 1.0197, same gain errors; the iterations are unchanged.
                                   # 60-119 / 120-179 / 180-239: cost 93 / 93 / 95 % against
                                   # 92 / 92 / 93 %, worst 1.8 / 18 / 1.9x against 11 / 4.1e5 /
                                   # 3.0x (135 was seen before the choice); fresh 240-299 /
                                   # 300-359: cost 88 / 95 % against 87 / 92 %. Offline training
                                   # only (the policy bank's pretraining included); online
                                   # updates have update_check (below)

online:
  batch_size: 15                   # N_b (printed in the seed)
  eps_b: 0.043                     # early stop on mean stage cost (pinned by arithmetic)
  confidence: 0.95                 # slope interval level (lab's code)
  exploration_sd: 0.3              # Gaussian noise on normalised actions while learning (inferred).
                                   # With u = pi(x) the action is a function of the state: on the
                                   # plant (benchmarks/pice_excitation.py, AB1, 35 updates) the 15
                                   # features of a phase's first batch have rank 3 and all 34
                                   # samples rank 3-6, so H cannot be identified; with SD 0.3
                                   # rank 15 in every phase
  evaluation_data: all             # evaluate on the offline set plus every online sample: one
                                   # batch is 15 equations for the 15 unknowns; on the plant (same
                                   # run, SD 0.3) the first batch's features have condition numbers
                                   # 3e2-5e3 per phase, all 34 samples 8e1-2e2
  reactivation_threshold: 0.172    # resume learning above this mean cost, 4 eps_b (inferred)
  reactivate_off_target: true      # also resume when fewer than reactivation_required of the
  reactivation_window: 10          # last reactivation_window updates since the stop reach the
  reactivation_required: 8         # loop's target set (inferred; the success rule turned round):
                                   # a duration error of 3.5 % of the cycle, outside the target
                                   # set, costs 0.011, a quarter of eps_b, so the cost rule alone
                                   # keeps a phase parked there (arithmetic, not a plant measurement)
  update_check: model              # an online update is put in force only where a linear model
                                   # fitted to its evaluation data rates the new policy no worse
                                   # than the one in force (the online counterpart of
                                   # final_check; pice_tuner.online). On a state box of 0.0145
                                   # (benchmarks/pice_lqr.py, system 185, noise-free) the
                                   # exploration leaves the box every step and the sampled
                                   # evaluation (condition 1e9) makes the second update 1e3x
                                   # worse: 1.41e7x the optimum after 135 updates without the
                                   # check, 1.13x with it (tests/test_pice_lqr.py). All six sets
                                   # (the README's online table, no early stop), with / without:
                                   # cost <= 1.1x on 100 / 98, 95 / 100, 98 / 95, 95 / 97, 88 /
                                   # 88, 98 / 97 % (345 of 360 either way), worst 12.7x / 1.41e7x,
                                   # median 1.0006 / 1.0012x. The check refuses 1432 of 3240
                                   # updates; where it costs (e.g. system 69, 1.66x against
                                   # 1.006x) the fitted model is right (1 % error) that the new
                                   # policy is worse from the data's states, which it is, while
                                   # it is better from the benchmark's start states: refused,
                                   # the same policy is evaluated again and learning stalls
  refused_update: retrain          # after a refused update, offline PICE (this preset's solver)
                                   # on the same evaluation data from the policy in force, put in
                                   # force where the same model rates it no worse (pice_tuner.online);
                                   # "keep" leaves the policy in force, and the next batch's
                                   # improvement of it is refused again: on systems 0-119 (no
                                   # early stop, 9 updates) 33 of 120 end in >= 5 refusals in a
                                   # row, 11 refuse all 8 after the first update (system 69:
                                   # 1.66x). Chosen on 0-59 and 60-119 alone (against keep and a
                                   # damped step, benchmarks/pice_lqr.py): cost <= 1.1x on 100 / 98 %
                                   # against 100 / 95 % (damped step 100 / 95 %), worst 1.08 / 1.11x
                                   # against 1.07 / 1.66x; with the early stop unchanged (38 / 45 %:
                                   # 81 of those 120 systems stop on their first batch, before any
                                   # update, as eps_b is the plant's). Then all six sets, untuned
                                   # (the README's online table, no early stop), retrain / keep:
                                   # cost <= 1.1x on 100 / 100, 98 / 95, 100 / 98, 98 / 95, 93 / 88,
                                   # 100 / 98 %, worst 2.19x / 12.7x, median 1.0006x either way,
                                   # 1351 / 1432 refusals left; with the early stop 38 / 38, 45 / 45,
                                   # 28 / 27, 45 / 43, 37 / 37, 50 / 50 % (240 of the 360 stop on
                                   # their first batch). On the plant (tests/test_tuning_closed_loop.py,
                                   # 96 updates) one retraining ran, 0.22 s

scaling:
  # x = [peak error / peak_error_deg, duration error / duration_error_fraction]
  peak_error_deg: 8.0
  duration_error_fraction: 0.24
  # Physical step per unit normalised action, per phase (STF, STE, SWF, SWE):
  # [dK Nm/deg, d theta_e deg, dC Nms/deg]. The lab's code: [0.05, 0.5, 0.0005] in every
  # phase, 1.0 deg theta_e in SWF. Here (inferred, for this plant) each step is the lab's
  # times clip(1 / r, 1, 4), where r is the largest effect of one lab step on its own phase's
  # features in units of the noise of one update's 4-stride mean, as measured by
  # benchmarks/pice_identifiability.py: STF K 0.18 (its phase's only lever once theta_e sits
  # on its 0 deg bound) and C 0.01, STE theta_e 0.13 and C 0.02: 4x; SWE C 0.33: 3x; every
  # other r is above 1.
  action_step:
    - [0.2, 0.5, 0.002]
    - [0.05, 2.0, 0.002]
    - [0.05, 1.0, 0.0005]
    - [0.05, 0.5, 0.0015]

loop:
  window_strides: 4                # gait cycles per impedance update (printed in the seed)
  settle_strides: 1                # strides skipped after an update: they ran partly under
                                   # the old impedance (a queued set takes effect at the next
                                   # heel strike) (inferred)
  min_valid_strides: 2             # a window with fewer valid strides is discarded (inferred)
  tolerance_peak_deg: 1.5          # target set (pinned by eps_b)
  tolerance_duration_fraction: 0.03
  safety_peak_error_deg: 8.0       # |peak error| above this in any phase: reset to the
                                   # trial's initial impedance (lab's code; 10 the alternative)
  success_window: 10               # a phase succeeds with success_required of the last
  success_required: 8              # success_window updates in the target set (the seed)
  latch_phase_success: true        # a phase that succeeded stays successful (the seed: "if
                                   # all four phases become successful"); false = all four
                                   # must hold 8 of 10 at the same update
  max_updates: 135                 # trial cap (the seed)
