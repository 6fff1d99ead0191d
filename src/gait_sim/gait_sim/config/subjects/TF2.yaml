# Virtual subject TF2: unilateral transfemoral amputee, short residual limb, slower cadence (the seed's TF2).
# Anthropometry is derived from height and mass with Winter's tables.
name: TF2
description: unilateral transfemoral amputee, short residual limb, slower cadence (the seed's TF2)
body:
  height_m: 1.68
  mass_kg: 70
prosthesis:
  device_mass_kg: 3.0
  knee_coulomb_friction_nm: 1.0
  knee_viscous_friction_nms_per_rad: 0.05
  ankle_stiffness_nm_per_rad: 500.0
  ankle_damping_nms_per_rad: 4.0
  flexion_stop_deg: 120.0
# The reactive person's residual hip is as strong as the sound hip times length_fraction
# (a shorter lever, less muscle: gait_sim.person.ReactiveGains.hip_strength_nm_per_kg).
residual_limb:
  kind: transfemoral
  length_fraction: 0.45
  socket_mass_kg: 1.1
gait:
  cadence_scale: 0.92
  stride_time_cv: 0.04
  hip_amplitude_cv: 0.05
