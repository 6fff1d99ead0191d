# FSM impedance controller of the powered knee (validated by knee_fsm_ic.settings).
# Angles in degrees, velocities in deg/s, times in seconds, loads as fractions.
# Knee flexion is positive, velocity positive in flexion, pylon load positive in
# compression. Every value is a default to be retuned, not a constant of the method.

torque_limit_nm: 80.0        # the seed's device: DC motor + ball screw, 80 Nm peak
detector: ds                 # ds (Dempster-Shafer evidence) | threshold (the lab's hard rules)
dwell_s: 0.05                # minimum time in a phase before any transition (both detectors)
timeout_s: 2.5               # no transition for this long -> safe mode and a fault event
hold_rejected_samples: 20    # NaN/inf samples: hold the last torque this many in a row, then 0 Nm
event_queue_size: 1024       # gait/fault events kept until drained; the oldest are dropped

# Expected phase durations before any stride has been measured; afterwards a running
# estimate of the measured durations takes over. Fractions from Winter's normative curve:
# STF heel strike -> stance peak (14 %), STE -> toe-off (61 %), SWF -> swing peak (71 %),
# SWE -> next heel strike.
timing:
  nominal_stride_s: 1.2
  nominal_phase_fractions: [0.14, 0.47, 0.10, 0.29]
  duration_ema_weight: 0.25

# Safety envelope for every impedance update (the same for every phase).
impedance_bounds:
  stiffness_nm_per_deg: [0.0, 10.0]
  equilibrium_deg: [0.0, 120.0]      # extension stop to flexion stop
  damping_nms_per_deg: [0.0, 0.3]

# Impedance rate limit of fsm_ic (knee_fsm_ic.watchdog.rate_violation): an update changing a
# parameter by more than this from the set in force is refused, except a return to the initial
# set (the tuner's safety reset). It must admit every tuner preset's largest step, action_step
# times the largest |u| (tests/test_config_single_source.py checks both presets).
max_impedance_step: {stiffness_nm_per_deg: 0.5, equilibrium_deg: 5.0, damping_nms_per_deg: 0.005}

# Initial impedance: K [Nm/deg], theta_e [deg], C [Nms/deg]. Found by
# benchmarks/impedance_search.py (CMA-ES over all twelve, walking each candidate through this
# FSM on AB1's treadmill walk; 15 generations from STF {3.5, 0, 0.2} and the former STE..SWE)
# and rounded. Measured on plant seeds 0, 3 and 7 (15 strides): peak errors -0.0..+0.2, -1.1,
# -0.2..+0.2, +0.8..+1.0 deg; duration errors -3.2..-0.5, +2.3..+3.3, +1.5..+3.4, -2.7..-2.6 %
# of the cycle. So the peaks lie well inside the target set (1.5 deg) and the durations near
# its edge (3 %), one seed's STF, STE or SWF just outside.
# Every shipped subject walks on both tasks with it (tests/test_fsm_closed_loop.py).
# Why the phases look as they do: STF is damped hard (0.2 Nms/deg) because the sphere-footed
# plant's knee otherwise stops flexing at 5-7 deg about 120 ms after heel strike, and the FSM
# takes that plateau for the stance-flexion peak: STE then began at 11 % of the cycle instead of
# 15 % and its soft spring flexed the knee a second time. The FSM's STE lasts until toe-off, and
# in pre-swing the knee flexes while the toe is still down (the weight has passed to the sound
# leg), so STE is a soft spring towards flexion; the stiff, strongly damped SWE slows the
# terminal swing so that the knee reaches extension just before heel strike.
impedance:
  stf: {stiffness_nm_per_deg: 3.6, equilibrium_deg: 0.0, damping_nms_per_deg: 0.2}
  ste: {stiffness_nm_per_deg: 0.32, equilibrium_deg: 22.0, damping_nms_per_deg: 0.0}
  swf: {stiffness_nm_per_deg: 0.79, equilibrium_deg: 43.0, damping_nms_per_deg: 0.033}
  swe: {stiffness_nm_per_deg: 1.36, equilibrium_deg: 0.0, damping_nms_per_deg: 0.157}

# A tuning trial's random initial impedance ("randomly selected, but feasible for walking";
# kneesim.sim.tuning.random_feasible_impedance, which still walks every draw) lies around the
# `impedance` above: K and C within +-relative_spread of it, rounded; a damping that is 0 there
# (STE's) in [0, zero_damping_high_nms_per_deg]; theta_e within +-equilibrium_half_range_deg
# (the swing peak moves about 0.8 deg per deg of SWF theta_e); both ends clipped to the bounds.
initial_impedance_spread:
  relative_spread: 0.4
  stiffness_decimals: 2
  damping_decimals: 3
  zero_damping_high_nms_per_deg: 0.005
  equilibrium_half_range_deg: {stf: 6.0, ste: 9.0, swf: 8.0, swe: 4.0}

# Safe mode (after a timeout): a stance-like support that holds the knee near
# extension and damps motion, so a loaded knee does not buckle while the FSM
# waits for toe-off and then heel-strike evidence to restart in STF.
safe_impedance: {stiffness_nm_per_deg: 3.0, equilibrium_deg: 5.0, damping_nms_per_deg: 0.05}

# Baseline: the lab's hard-threshold rules (pice-parameters.md). Every condition of a rule
# must hold on the raw sample (logical AND), after dwell_s in the phase.
#   STF->STE: knee flexed > stance_flexion_deg AND velocity <= stopped_velocity_deg_s
#   STE->SWF: load < unloading_fraction_bw * body weight (toe-off)
#   SWF->SWE: knee flexed > swing_flexion_deg AND velocity <= stopped_velocity_deg_s
#   SWE->STF: load > loading_fraction_bw * body weight (heel strike)
threshold:
  stance_flexion_deg: 5.0
  swing_flexion_deg: 10.0
  stopped_velocity_deg_s: 0.0
  loading_fraction_bw: 0.2
  unloading_fraction_bw: 0.1

# Dempster-Shafer detector (knee_fsm_ic.detectors.DempsterShaferDetector; design notes in
# knee_fsm_ic.evidence). Each source is a ramp (evidence.ramp_mass):
#   s = clip(0.5 + (value - threshold) / width, 0, 1)   (mirrored for "below" sources)
#   m(T) = max_belief * s,  m(N) = max_disbelief * (1 - s),  m(Theta) = the rest,
# so every source keeps at least 1 - max(max_belief, max_disbelief) as ignorance, and
# max_disbelief: 0 makes a source one-sided. threshold and width are in the unit the key
# names. "fraction" of load means load / running mean stance load of this subject (so one
# parameter set serves all subjects); "time_fraction" is time in phase / expected duration.
# The detector's angle is the median of 3 samples, low-passed at signal_cutoff_hz, and its
# velocity the slope of that; its load is the median of 3 samples.
dempster_shafer:
  belief_threshold: 0.8            # combined Bel(T) at or above this, for the transition's
                                   # confirm_s [s], fires (confirmation rejects load glitches)
  signal_cutoff_hz: 25.0
  stance_load_ema_weight: 0.3      # stance-load estimate: running mean over stances ...
  stance_load_range_bw: [0.4, 2.0] # ... clamped to this range of body weight
  stance_loaded_fraction: 0.5      # STF has carried load once its load reached this fraction
  stf_to_ste:                      # stance flexion peak
    confirm_s: 0.003
    flexion_deg: {threshold: 5.0, width: 4.0, max_belief: 0.3, max_disbelief: 0.6}
    extension_velocity_deg_s: {threshold: -10.0, width: 30.0, max_belief: 0.7, max_disbelief: 0.6}
    peak_drop_deg: {threshold: 0.75, width: 1.0, max_belief: 0.8, max_disbelief: 0.0}
    unloaded_fraction: {threshold: 0.2, width: 0.1, max_belief: 0.9, max_disbelief: 0.0}
    time_fraction: {threshold: 0.7, width: 0.6, max_belief: 0.3, max_disbelief: 0.6}
  ste_to_swf:                      # toe-off
    # The plant's foot leaves the ground still carrying 0.5-1.0 BW (gait_sim.plant.
    # LIFT_OFF_FRACTION), so the filtered load falls from there: at 0.2 of the stance load
    # toe-offs were detected 18-21 ms late, at 0.3 they are 14-16 ms late.
    confirm_s: 0.003
    unloaded_fraction: {threshold: 0.3, width: 0.1, max_belief: 0.9, max_disbelief: 0.9}
    flexion_rise_deg: {threshold: 5.0, width: 6.0, max_belief: 0.4, max_disbelief: 0.0}
    time_fraction: {threshold: 0.6, width: 0.6, max_belief: 0.3, max_disbelief: 0.6}
  swf_to_swe:                      # swing flexion peak
    confirm_s: 0.003
    flexion_deg: {threshold: 10.0, width: 6.0, max_belief: 0.3, max_disbelief: 0.6}
    extension_velocity_deg_s: {threshold: -20.0, width: 40.0, max_belief: 0.7, max_disbelief: 0.7}
    peak_drop_deg: {threshold: 1.0, width: 1.5, max_belief: 0.8, max_disbelief: 0.0}
    loaded_fraction: {threshold: 0.3, width: 0.2, max_belief: 0.9, max_disbelief: 0.0}
    time_fraction: {threshold: 0.4, width: 0.4, max_belief: 0.3, max_disbelief: 0.6}
  swe_to_stf:                      # heel strike
    # Low, because the load cell's 15 Hz low-pass slows the rise: at 0.2 of the stance
    # load heel strikes came 15-18 ms after contact on the TF subjects' treadmill walks,
    # at 0.1 they come 4-10 ms after it, and the noise tests still see no false one.
    confirm_s: 0.003
    loaded_fraction: {threshold: 0.1, width: 0.08, max_belief: 0.9, max_disbelief: 0.9}
    extension_deg: {threshold: 20.0, width: 20.0, max_belief: 0.3, max_disbelief: 0.0}
    time_fraction: {threshold: 0.6, width: 0.6, max_belief: 0.3, max_disbelief: 0.3}
