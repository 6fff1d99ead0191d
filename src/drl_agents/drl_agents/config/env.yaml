# TransfemoralWalkEnv settings (validated by drl_agents.env.EnvConfig). SI units.
subject: TF1
init: reference            # reference-state initialisation at a random gait phase; "fixed": phase 0
physics_substeps: 5        # physics steps per 0.005 s control step
activation_tau_s: 0.01     # Thelen 2003 muscle activation / deactivation time constants
deactivation_tau_s: 0.04
actuator_tau_s: 0.01       # prosthetic knee and ankle actuators
peak_torque_nm_per_kg:
  hip_flexor: 1.5
  hip_extensor: 2.0
  knee_flexor: 1.2
  knee_extensor: 2.0
  ankle_dorsiflexor: 0.6
  ankle_plantarflexor: 2.0
residual_hip_strength: 0.8
ankle_torque_limit_nm: 120.0
joint_damping_nms_per_rad_per_kg: 0.02
