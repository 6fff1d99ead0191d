# Parameters of the fsm_ic node (knee_fsm_ic.fsm_node; descriptors and ranges there).
fsm_ic:
  ros__parameters:
    subject: AB1                  # body weight for the detector's load fractions
    controller_config: ""         # "" = the packaged config/controller.yaml
    sample_period_s: 0.001        # the plant's period: stamps map back to k * period exactly
    # Impedance at start, rows STF, STE, SWF, SWE of [K Nm/deg, theta_e deg, C Nms/deg]:
    # kneesim.walk.DEFAULT_IMPEDANCE, the set that walks the plant (the in-process trials' start).
    initial_impedance: [4.5, 5.0, 0.05, 1.0, 10.0, 0.03, 0.15, 50.0, 0.004, 0.3, 5.0, 0.012]
