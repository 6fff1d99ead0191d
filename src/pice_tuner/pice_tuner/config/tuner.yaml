# PICE impedance tuner, preset "seed": the seed's method with its stated parameters
# (validated by pice_tuner.config.TunerConfig; the default of `kneesim tune`, the nodes and
# `kneesim experiment`). The project's changes are the preset "calibrated"
# (tuner-calibrated.yaml), each with the measurement that justifies it.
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
  cycle_rule: best                 # a policy-iteration cycle ends in its member of lowest
                                   # estimated cost (the seed says nothing about cycles;
                                   # "none" iterates to the cap and keeps the last iterate)
  cycle_tol: 0.0                   # a cycle is an exact repeat (within eps_a)
  cycle_estimate: q                # that cost from the policy's own Q (model-free)
  cost_floor: false                # E = PSD cone and ball, as in the seed
  final_check: none                # the last policy (or a cycle's member) is returned

online:
  batch_size: 15                   # N_b (printed in the seed)
  eps_b: 0.043                     # early stop on mean stage cost (pinned by arithmetic)
  confidence: 0.95                 # slope interval level (lab's code)
  exploration_sd: 0.0              # Algorithm 2 applies u = pi_i(x), no added noise
  evaluation_data: batch           # each update evaluates on the batch it completes (Algorithm 2)
  reactivation_threshold: null     # after an early stop the policy stays (the seed does not say
  reactivate_off_target: false     # what triggers learning again)
  reactivation_window: 10          # (used only by the off-target rule)
  reactivation_required: 8
  update_check: none               # every update is put in force (Algorithm 2)

scaling:
  # x = [peak error / peak_error_deg, duration error / duration_error_fraction]
  peak_error_deg: 8.0
  duration_error_fraction: 0.24
  # Physical step per unit normalised action, per phase (STF, STE, SWF, SWE):
  # [dK Nm/deg, d theta_e deg, dC Nms/deg], the lab's code: [0.05, 0.5, 0.0005] in every
  # phase, 1.0 deg theta_e in SWF (pice-parameters.md).
  action_step:
    - [0.05, 0.5, 0.0005]
    - [0.05, 0.5, 0.0005]
    - [0.05, 1.0, 0.0005]
    - [0.05, 0.5, 0.0005]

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
