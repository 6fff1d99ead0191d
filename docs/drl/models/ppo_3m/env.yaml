activation_tau_s: 0.01
actuator_tau_s: 0.01
ankle_torque_limit_nm: 120.0
deactivation_tau_s: 0.04
init: reference
joint_damping_nms_per_rad_per_kg: 0.02
peak_torque_nm_per_kg:
  ankle_dorsiflexor: 0.6
  ankle_plantarflexor: 2.0
  hip_extensor: 2.0
  hip_flexor: 1.5
  knee_extensor: 2.0
  knee_flexor: 1.2
physics_substeps: 5
residual_hip_strength: 0.8
subject: TF1
