# Target features per task (validated by knee_fsm_ic.features.TaskTargets).
# Per phase STF, STE, SWF, SWE: P_d = knee angle at the phase's feature point [deg]
# (STF max, STE min, SWF max, SWE min), D_d = interval from the previous feature point
# (from heel strike for D_1) as a fraction of the gait cycle.
#
# Derivation (pice-parameters.md, normative-gait.md):
# - Winter's normative curve (able-bodied, 1.43 m/s, toe-off at 61 %) has its feature points
#   at 16.3 deg / 14 %, 5.2 deg / 39 %, 66.6 deg / 71 %, -3.0 deg / 97 % of the cycle, so
#   D = [0.14, 0.25, 0.32, 0.26] at that speed (the lab's real-device row was
#   [0.17, 0.25, 0.32, 0.26]).
# - Slower walking stands longer: toe-off at 66.5 % at 0.6 m/s and 63 % at 1.0 m/s
#   (normative-gait.md; gait_sim.subject.SPEED_TIMING, which the plant walks by). The feature
#   times are warped as the plant's human model warps its reference stride: piecewise
#   linearly, stance (0-61 %) onto 0 to the task's stance fraction, swing onto the rest.
#   Treadmill (0.6 m/s): 15.3 %, 42.5 %, 75.1 %, 97.4 %, D = [0.153, 0.273, 0.326, 0.223].
#   Level ground (about 1.0 m/s): 14.5 %, 40.3 %, 72.5 %, 97.2 %, D = [0.145, 0.258, 0.322, 0.247].
#   Unwarped, the 1.43 m/s timing asked the 0.6 m/s swing peak to come 4 % of a cycle after
#   toe-off instead of Winter's 10 %.
# - Prosthesis users walking slowly flex the knee less than Winter's subject. For slow
#   treadmill walking (0.6 m/s in the PICE trials) the lab used P = [8, 1, 50, 1] deg in one
#   study and [7, 0, 45, 1] deg in another; treadmill takes the first.
# - The SWE target cannot lie below the 0 deg extension stop of the prosthetic knee (Winter's
#   -3.0 deg is hyperextension), hence 1 deg, the lab's value.
# - level_ground (self-paced, faster than the 0.6 m/s treadmill, slower than Winter's 1.43 m/s)
#   is this project's inference, not a published row: STF, STE and SWF halfway between the
#   treadmill targets and Winter's values ((8 + 16.3) / 2, (1 + 5.2) / 2, (50 + 66.6) / 2),
#   SWE at 1 deg as above. Retune per subject.
tasks:
  treadmill:
    peak_angle_deg: [8.0, 1.0, 50.0, 1.0]
    duration_fraction: [0.153, 0.273, 0.326, 0.223]
  level_ground:
    peak_angle_deg: [12.2, 3.1, 58.3, 1.0]
    duration_fraction: [0.145, 0.258, 0.322, 0.247]
