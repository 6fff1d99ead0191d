# Parameters of the impedance_update node (pice_tuner.update_node; descriptors and ranges there).
impedance_update:
  ros__parameters:
    task: treadmill               # target features of this task
    tuner_config: ""              # "" = the packaged preset tuner_preset
    tuner_preset: seed            # seed (the seed's method) | calibrated (config/tuner-calibrated.yaml)
    max_updates: 135              # trial cap (the seed)
    stop_after_updates: 0         # 0 = run to the trial's end; kneesim launch --updates N sets it
    exit_at_trial_end: true       # false: stay up after the trial (the soak benchmark)
    max_sample_gap_s: 0.02        # a longer gap in /knee/fsm/state discards the stride it falls in [s]
    action_timeout_s: 5.0
