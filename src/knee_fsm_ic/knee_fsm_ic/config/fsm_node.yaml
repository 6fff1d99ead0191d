# Parameters of the fsm_ic node (knee_fsm_ic.fsm_node; descriptors and ranges there).
fsm_ic:
  ros__parameters:
    # body_weight_n: the subject's body weight [N] for the detector's load fractions; required,
    # no default here: kneesim launch passes the subject's (gait_sim.subject.body_weight_n).
    controller_config: ""         # "" = the packaged config/controller.yaml
    sample_period_s: 0.001        # the plant's period: stamps map back to k * period exactly
    # initial_impedance: 12 values, rows STF, STE, SWF, SWE of [K Nm/deg, theta_e deg, C Nms/deg].
    # Unset = the `impedance` block of the controller configuration (the set the FSM walks with).
    mode: lockstep                # the plant's mode (kneesim launch sets it): realtime -> wall-clock watchdog
    # Sample watchdog (knee_fsm_ic.watchdog): a gap between samples above the window -> damping-only
    # safe mode. Lockstep: gaps of the sample stamps only (a wall-clock silence is a paused plant).
    watchdog_window_s: 0.02       # 20 ms = 20 samples at 1 kHz
    watchdog_recover_samples: 20  # regular samples in a row that end the safe mode
    safe_damping_nms_per_deg: 0.05  # C of the damping-only torque (the safe impedance's damping)
    # max_impedance_step: 3 values [dK Nm/deg, d theta_e deg, dC Nms/deg], the impedance rate
    # limit. Unset = the controller configuration's `max_impedance_step`.
    diagnostics_period_s: 1.0     # /diagnostics, wall time
    gc: freeze                    # freeze | default: gc.freeze() after start-up (kneesim_core.node_support)
