# Parameters of the fsm_ic node (knee_fsm_ic.fsm_node; descriptors and ranges there).
fsm_ic:
  ros__parameters:
    subject: AB1                  # body weight for the detector's load fractions
    controller_config: ""         # "" = the packaged config/controller.yaml
    sample_period_s: 0.001        # the plant's period: stamps map back to k * period exactly
    # initial_impedance: 12 values, rows STF, STE, SWF, SWE of [K Nm/deg, theta_e deg, C Nms/deg].
    # Unset = the `impedance` block of the controller configuration (the set the FSM walks with).
