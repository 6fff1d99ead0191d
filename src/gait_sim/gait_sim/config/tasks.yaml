# Walking tasks. Speeds in m/s. The PICE seed's trials: treadmill at 0.6 m/s and
# self-paced level-ground walking.
tasks:
  treadmill:
    kind: treadmill
    speed_m_s: 0.6
    # The subject holds on to the treadmill's handrails / a harness: a fore-aft
    # tether to the belt frame keeps them on the belt.
    harness_stiffness_n_per_m: 3000.0
    harness_damping_ns_per_m: 600.0
    # The reactive person (gait_sim.person) is not harnessed: it holds the handrails,
    # a horizontal spring-damper on the pelvis towards the belt frame (the plant
    # reports the force).
    handrail_stiffness_n_per_m: 500.0
    handrail_damping_ns_per_m: 150.0
  level_ground:
    kind: level_ground
    speed_m_s: 1.0
    # Self-paced: the speed drifts slowly (Ornstein-Uhlenbeck) around the mean.
    speed_drift_sd_m_s: 0.05
    speed_drift_time_constant_s: 20.0
    # No belt: a softer tether (think of a body-weight-support trolley that
    # follows the subject) only keeps the planar model from drifting off.
    harness_stiffness_n_per_m: 1500.0
    harness_damping_ns_per_m: 400.0
    # The reactive person walks free: no handrail.
    handrail_stiffness_n_per_m: 0.0
    handrail_damping_ns_per_m: 0.0
