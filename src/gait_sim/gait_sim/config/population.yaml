# Population distributions of virtual subjects (`kneesim subjects sample`, gait_sim.population).
#
# Each kind of subject (ab: able-bodied with a bypass adapter; tf: unilateral transfemoral)
# draws its sex, then height and body-mass index per sex, and the other parameters from the
# distributions below. Every distribution states its source. Where the source is not one of
# the project's reference files (shared/reference/), it is a published range quoted from the
# literature and marked "(literature, not in shared/reference)"; check it before relying on it.
#
# Checked against shared/reference (normative-gait.md, pice-parameters.md, gait-models.md) on
# 2026-12-20 (issue 23): each drawn value's source ends with a bracket saying what those files
# support: [ref: partly, FILE] only the part named is there; [ref: none] nothing in them supports
# it (a literature value quoted from memory, or a choice of ours; unverified). None is fully
# supported. No value was found contradicted by them, so none was changed. Winter's
# anthropometry (normative-gait.md) fixes segment fractions, not the population's spread.
# Truncation bounds ("low"/"high" of a normal) are rejection bounds: a draw outside is drawn
# again, so the distribution inside keeps its shape.
#
# What is fixed here, not drawn, is what the shipped subjects (config/subjects/) fix.
# Every draw is written as a subject YAML and loaded with gait_sim.subject.load_subject,
# exactly like a shipped subject.

kinds:
  ab:
    description: able-bodied adult walking with a bypass adapter
    residual_limb_kind: able_bodied_adapter
    male_fraction:
      value: 0.5
      source: "a lab sample of able-bodied volunteers, both sexes (a choice) [ref: none]"
    height_m:
      male: {dist: normal, mean: 1.753, sd: 0.072, low: 1.55, high: 1.95}
      female: {dist: normal, mean: 1.613, sd: 0.066, low: 1.45, high: 1.80}
      source: >-
        adult means of NHANES 2015-2018 (Fryar et al. 2021, Vital Health Stat 3(46): men 175.3 cm,
        women 161.3 cm); SD 7.2 / 6.6 cm from NHANES 1960-62 (Vital Health Stat 11(8): 2.85 / 2.58 in)
        (literature, not in shared/reference); truncated to the plant's calibrated range of walking
        [ref: none; the only bodies there are Winter's one subject, 56.7 kg, and Geyer's 80 kg model]
    bmi_kg_m2:
      male: {dist: normal, mean: 26.5, sd: 3.5, low: 19.0, high: 33.0}
      female: {dist: normal, mean: 25.0, sd: 4.0, low: 18.5, high: 33.0}
      source: >-
        BMI of adults fit to walk on a treadmill with a 3 kg device; NHANES 2015-2018 adult mean BMI is
        about 29 (literature, not in shared/reference), shifted down for study volunteers and truncated
        below class II obesity (means and SDs are a choice) [ref: none]
    residual_limb_length_fraction:
      {dist: fixed, value: 1.0, source: "the bypass adapter keeps the whole thigh (shipped AB1, AB2)"}
    socket_mass_kg:
      {dist: fixed, value: 0.5, source: "the bypass adapter's socket (shipped AB1, AB2)"}
    device_mass_kg:
      dist: uniform
      low: 2.5
      high: 4.0
      source: >-
        knee unit, pylon and foot: the seed's powered knee weighs "a few kilograms"
        (shared/reference/normative-gait.md, shipped subjects 3.0 kg); powered knees of the literature
        weigh about 1.5-3.5 kg, plus about 1 kg of pylon and foot (literature, not in shared/reference)
        [ref: partly, normative-gait.md "a few kilograms" (knee, pylon and foot); the 1.5-3.5 kg and
        the bounds: none]
    cadence_scale:
      dist: normal
      mean: 1.0
      sd: 0.04
      low: 0.92
      high: 1.08
      source: >-
        cadence at a given speed varies by a few percent between able-bodied adults (literature, not in
        shared/reference); shipped AB1 1.00, AB2 1.04 (normative-gait.md timing table scaled)
        [ref: partly, normative-gait.md gives cadence against speed (81-85 steps/min at 0.43-0.50 m/s,
        112 at 1.3 m/s), not its spread between people at one speed: the SD 4 % is unverified]
    stride_time_cv:
      dist: uniform
      low: 0.015
      high: 0.03
      source: >-
        stride-time CV of healthy adults, about 1.5-3 % (Hausdorff et al. 1996, J Appl Physiol 80:1448)
        (literature, not in shared/reference); shipped AB1 2 %, AB2 2.5 % [ref: none]
    hip_amplitude_cv:
      {dist: uniform, low: 0.02, high: 0.04, source: "around the shipped AB1, AB2 (3 %) [ref: none]"}
    knee_coulomb_friction_nm:
      dist: uniform
      low: 0.5
      high: 2.0
      source: >-
        friction of a ball-screw knee drive, a fraction of its 80 Nm peak (shared/reference seed device);
        the shipped subjects' 1.0 Nm, half to twice that [ref: partly, normative-gait.md and
        pice-parameters.md: DC motor, ball screw, 80 Nm peak; no friction value: the range is a choice]
    knee_viscous_friction_nms_per_rad:
      dist: uniform
      low: 0.03
      high: 0.1
      source: "the shipped 0.05 Nms/rad, roughly half to twice (a choice) [ref: none]"
    ankle_stiffness_nm_per_rad_per_kg:
      dist: uniform
      low: 5.0
      high: 8.5
      source: >-
        prosthetic feet are chosen by body-weight category, so the passive ankle stiffness scales with
        body mass; the shipped subjects' 500 Nm/rad at 75 kg (6.7 Nm/rad/kg) -25/+27 %; no measured
        range in shared/reference [ref: none; the only ankle there, gait-models.md section 8, is a
        throw-away prototype's choice of 300 Nm/rad at 75 kg (4.0 Nm/rad/kg), below this range]
    fixed:
      prosthesis: {ankle_damping_nms_per_rad: 4.0, flexion_stop_deg: 120.0}

  tf:
    description: unilateral transfemoral amputee
    residual_limb_kind: transfemoral
    male_fraction:
      value: 0.7
      source: >-
        most people with a transfemoral amputation are men (about two in three to three in four in
        amputee registries; literature, not in shared/reference) [ref: none]
    height_m:
      male: {dist: normal, mean: 1.753, sd: 0.072, low: 1.55, high: 1.95}
      female: {dist: normal, mean: 1.613, sd: 0.066, low: 1.45, high: 1.80}
      source: "as for ab (NHANES; literature, not in shared/reference) [ref: none]"
    bmi_kg_m2:
      male: {dist: normal, mean: 26.5, sd: 3.5, low: 19.0, high: 33.0}
      female: {dist: normal, mean: 25.0, sd: 4.0, low: 18.5, high: 33.0}
      source: "as for ab; body mass here includes the prosthesis, as in the shipped subjects [ref: none]"
    residual_limb_length_fraction:
      dist: uniform
      low: 0.35
      high: 0.8
      source: >-
        residual femur length / sound femur length from short to long transfemoral residual limbs
        (literature classes: short below about 1/3, long above about 2/3 of the femur; literature,
        not in shared/reference); shipped TF1 0.55, TF2 0.45 [ref: partly, gait-models.md: the
        MyoHub transfemoral model keeps 50 % of the femur, one model inside the range; the classes
        and bounds: none]
    socket_mass_kg:
      {dist: uniform, low: 0.8, high: 1.5, source: "around the shipped TF1 1.2 kg, TF2 1.1 kg [ref: none]"}
    device_mass_kg:
      dist: uniform
      low: 2.5
      high: 4.5
      source: >-
        as for ab, up to 4.5 kg for heavier knee units and feet (literature, not in shared/reference)
        [ref: partly, normative-gait.md "a few kilograms"; the 4.5 kg bound: none]
    cadence_scale:
      dist: uniform
      low: 0.86
      high: 1.0
      source: >-
        transfemoral users walk with a lower cadence than able-bodied adults at the same speed; shipped
        TF1 0.94, TF2 0.92 [ref: none; gait-models.md marks measured transfemoral timing and knee
        curves unverified and has only a qualitative stance asymmetry]
    stride_time_cv:
      dist: uniform
      low: 0.025
      high: 0.06
      source: >-
        stride-time variability of transfemoral prosthesis users is higher than able-bodied
        (literature, not in shared/reference); shipped TF1 3.5 %, TF2 4 % [ref: none]
    hip_amplitude_cv:
      {dist: uniform, low: 0.035, high: 0.07, source: "around the shipped TF1, TF2 (5 %) [ref: none]"}
    knee_coulomb_friction_nm:
      {dist: uniform, low: 0.5, high: 2.0, source: "as for ab (the same device) [ref: partly, as for ab]"}
    knee_viscous_friction_nms_per_rad:
      {dist: uniform, low: 0.03, high: 0.1, source: "as for ab (the same device) [ref: none]"}
    ankle_stiffness_nm_per_rad_per_kg:
      {dist: uniform, low: 5.0, high: 8.5, source: "as for ab [ref: none]"}
    fixed:
      prosthesis: {ankle_damping_nms_per_rad: 4.0, flexion_stop_deg: 120.0}
