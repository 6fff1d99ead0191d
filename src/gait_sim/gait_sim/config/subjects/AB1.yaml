# Virtual subject AB1: able-bodied male with a bypass adapter (the seed's AB1).
# Anthropometry is derived from height and mass with Winter's tables.
name: AB1
description: able-bodied male with a bypass adapter (the seed's AB1)
body:
  height_m: 1.78
  mass_kg: 75
prosthesis:
  device_mass_kg: 3.0
  knee_coulomb_friction_nm: 1.0
  knee_viscous_friction_nms_per_rad: 0.05
  ankle_stiffness_nm_per_rad: 500.0
  ankle_damping_nms_per_rad: 4.0
  flexion_stop_deg: 120.0
residual_limb:
  kind: able_bodied_adapter
  length_fraction: 1.0
  socket_mass_kg: 0.5
gait:
  cadence_scale: 1.00
  stride_time_cv: 0.02
  hip_amplitude_cv: 0.03
