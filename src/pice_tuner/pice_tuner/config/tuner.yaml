# PICE impedance tuner (validated by pice_tuner.config.TunerConfig).
# Sources: the seed (000_3b22ce79e5764ca9.txt) printed only some numbers; the others come
# from pice-parameters.md. "inferred" marks a value neither the seed nor the lab's code gives.

pice:
  alpha: 0.9                       # discount (lab's code)
  delta: 100.0                     # radius of the Frobenius ball of eq. 21 (lab's code)
  r_s_diag: [1.0, 0.5]             # R_s on scaled states (pinned by eps_b = 0.043)
  r_a_diag: [1.0e-5, 1.0e-5, 1.0e-5]  # R_a on normalised actions (lab's code default; unconfirmed)
  eps_a: 1.0e-4                    # offline tolerance on ||r_i - r_(i-1)|| (lab's code)
  max_offline_iterations: 50       # cap of Algorithm 1 (inferred)
  evaluation: exact                # exact (LSTD + certified constrained solve) | paper (eq. 20-22)

online:
  batch_size: 15                   # N_b (printed in the seed)
  eps_b: 0.043                     # early stop on mean stage cost (pinned by arithmetic)
  confidence: 0.95                 # slope interval level (lab's code)
  exploration_sd: 0.3              # Gaussian noise on normalised actions while learning (inferred;
                                   # 0.1 gave Table I 4/5 pre-trained, 1/5 random; 0.3 5/5 and 2/5)
  reactivation_threshold: 0.172    # resume learning above this mean cost, 4 eps_b (inferred)
  reactivate_off_target: true      # also resume when fewer than reactivation_required of the
  reactivation_window: 10          # last reactivation_window updates since the stop reach the
  reactivation_required: 8         # loop's target set (inferred; the success rule turned round)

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
  # other r is above 1. Table I (benchmarks/pice_closed_loop.py --detector ds, 5 seeds)
  # reached success from random / pre-trained policies on 2/5 / 5/5 seeds with the lab's
  # steps (before samples recorded the applied action), 4/5 / 4/5 with these.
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
