"""A reactive person: the sound leg and the residual hip driven from the body's own state.

The alternative to the scripted person of :mod:`gait_sim.human` (``Plant(person=
"reactive")``). Nothing here follows a clock or a clip. It is a SIMBICON-style
balance controller (Yin, Loken and van de Panne 2007; notes and parameters in
``shared/reference/gait-models.md`` sections 4 and 8):

* **Event-driven by its own foot contacts.** Each leg is in stance, pre-swing or
  swing (:class:`LegState`). A leg in stance enters pre-swing when the other foot
  lands, swing when its own foot leaves the ground, and stance again when its foot
  lands after at least :attr:`ReactiveGains.min_swing_s` of swing. Contact is the
  foot's vertical ground force with hysteresis (on above ``contact_on_n``, off
  below ``contact_off_n``), as the prototype needed.
* **Swings a trailing foot that does not come off** (optional): a leg in pre-swing longer
  than :attr:`ReactiveGains.max_pre_swing_s` enters swing even while its foot still touches
  the ground, so the hip's whole swing drive lifts it (the hip flexors initiate swing;
  pre-swing is about 12 % of the stride, 0.16-0.18 s at these strides). Off (inf) in the
  defaults. Measured with SOFT_LANDING_GAINS on the treadmill (20 s walks): TF1 and TF2 fall
  at 1.6 s on noise seeds 1 and 2 because of the start pose alone (seed 0's pose with seed 1's
  or 2's sensor noise walks; seed 1's or 2's pose with seed 0's noise falls): the reference
  stride's hip excursion the walk starts from is 0.845, 0.777 and 0.710 for TF1 on seeds 0-2,
  and TF1 falls with it at 0.78 and below, walks from 0.80 to 0.90 (5 s walks; at 0.95 it
  falls at 4.9 s). At the first sound landing the trailing prosthetic toe unloads to 25-50 N,
  above ``contact_off_n`` (20 N), so the leg
  stays in pre-swing 0.42 s (seed 0: 0.13 s), its hip at ``pre_swing_hip_gain`` while the
  foot drags and the knee flexes to 54 deg on the ground; the swing that follows aims the
  thigh 44 deg forward, lands 34 deg ahead with the pelvis at 0.835 m, and the knee buckles
  under the motor's 80 Nm. After the first two steps the prosthetic pre-swings last 0.08-0.16 s,
  the sound ones at most 0.23 s for TF1 and 0.12 s for AB1, AB2 and TF2 (20 s walks, seed 0,
  both tasks); the first prosthetic pre-swing is 0.35-0.41 s for AB1 and AB2 too, who survive
  it. With a limit of 0.15, 0.2 or 0.25 s all six TF treadmill walks (seeds 0-2) walk 20 s,
  with 0.3 s two still fall.
* **Balances the trunk with its stance hip.** The trunk needs the torque
  ``T = kp (lean_target - lean) - kd * lean_rate``; the hips are the only joints
  that act on it, so the stance hip supplies ``T`` less whatever the other hip does
  (in double support the stance hip is the leading leg's).
* **Places its swing foot from its state.** The swing thigh is driven to the
  world-frame angle ``swing_hip + c_d * d + c_v * (v - v_target)``, ``d`` the
  pelvis's lead over the stance ankle [m] and ``v`` its forward speed [m/s]: a
  body ahead of its foot or too fast takes a longer step.
* The sound knee and ankle are PD joints with per-state targets (a flexing then
  extending swing knee, a dorsiflexed swing ankle, a push-off in pre-swing). The
  prosthetic knee is the device's; the prosthetic ankle is passive.
* **Guards the prosthetic knee with the residual hip.** In prosthetic stance, a knee flexed
  beyond :attr:`ReactiveGains.knee_guard_from` adds a residual-hip extension torque
  ``knee_guard * (knee - knee_guard_from)``: transfemoral users stabilise the knee so, by
  hip extension in early stance (the thigh pulled back with the foot fixed extends the
  knee). Off (0) in the defaults; benchmarks/fit_reactive_person.py searches it.
* **Shifts its weight before lifting the trailing sound leg** (optional): for
  :attr:`ReactiveGains.weight_shift_s` after the prosthetic foot lands, the trailing sound
  knee and ankle keep their stance targets instead of flexing and pushing off at once.
  Off (0) in the defaults: held 0.05-0.3 s it fell sooner on AB1's treadmill walk (seeds 0-3).
* **Swings the residual limb as transfemoral users do** (optional): for
  :attr:`ReactiveGains.residual_lift_s` after the prosthetic toe-off, the residual hip aims
  :attr:`ReactiveGains.residual_swing_lift` above its placement target (a hip-flexion pull
  that flexes the passive knee by the shank's inertia); after it, the hip returns to the
  placement target and adds an extension torque ``swing_knee_guard * knee`` while the
  prosthetic knee is flexed: the hip extensor moment of terminal swing with which
  transfemoral users extend the knee before heel strike (the thigh decelerated, the shank
  swings forward). Off (0) in the defaults. Measured on AB1's treadmill walk (seed 0, 20 s)
  from AB1_TREADMILL_GAINS, which lands on a knee flexed 15 deg that buckles to 38 deg under
  the motor's 80 Nm: lift 0.2 rad for 0.2 s with guard 2 Nm/rad/kg lengthened the
  prosthetic stance 0.31 -> 0.50 and lowered the first sound GRF hump 3.96 -> 2.67 BW, but
  fell at 16.9 s; guard alone at 1-6 fell in 1.4-5.9 s.
* **Pulls off gently** (optional): in pre-swing the hip's torque is at most
  :attr:`ReactiveGains.pre_swing_hip_limit` per kg, the hip-flexor pull-off of Winter's H3
  burst (about 0.6 Nm/kg in able-bodied walking; gait_sim.human.PULL_OFF_NM_PER_KG) rather
  than the whole hip strength. Unlimited (inf) in the defaults.
* **Lands on the sound leg as a person does** (optional): for
  :attr:`ReactiveGains.loading_response_s` after the sound foot lands, the sound knee aims at
  :attr:`ReactiveGains.loading_knee` with its own, lower stiffness and longer damping time
  (``loading_knee_stiffness``, ``loading_knee_damping_time``): the quadriceps yielding
  eccentrically in loading response, the knee flexing 15-20 deg by 12 % of the cycle (Perry;
  Winter's K1 power absorption), and the sound ankle is driven to a flat foot (sole angle 0)
  with ``loading_ankle_stiffness`` instead of its stance or vault target: the pretibial
  muscles lowering the forefoot at the heel rocker (Perry), not the calf pushing. In late swing
  the sound knee's damping is :attr:`ReactiveGains.late_swing_knee_damping_scale` times its
  own: the hamstrings decelerating the shank in terminal swing (Winter's K4 burst), so that
  the foot is not whipped into the ground. Off (0 s, 1) in the defaults. Measured with
  ROBUST_TREADMILL_GAINS on AB1's treadmill walk (seed 0, 20 s): the sound foot lands
  0.46-0.50 s into swing, 0.03-0.07 s after its knee began to extend (``early_swing_s``
  0.43 s), the knee still flexed 27-54 deg and extending at 8-15 rad/s, the foot coming
  down at 3.4-3.8 m/s, the ground force peaking at up to 6.3 BW within 3 ms of contact; the
  stance knee (target 11 deg) and ankle (from 29 deg dorsiflexion to 0 or the vault's
  -15 deg) then push the pelvis up 7-21 cm, into flights (both feet unloaded) of up to 0.2 s.
  A CMA-ES search of every gain from there (benchmarks/fit_reactive_person.py, treadmill
  seed 0 of each subject, 20 s) landed the foot at 1.0-1.7 m/s, the peak 80-100 ms after
  contact, and walked all four treadmills and AB1's and AB2's level ground 120 s on seed 0
  (stance 0.56-0.61, toe-off knee 20-30 deg, CV 1-2 % but TF1's 7 %, level-ground first
  hump 1.6-1.8 BW against 3.4), but TF1 and TF2 fell at 1.6 s on seeds 1 and 2 and AB1 at
  26 s on seed 1: SOFT_LANDING_GAINS, not seed-robust; tests/test_reactive_person.py measures
  the mechanism on ROBUST_TREADMILL_GAINS.
* **Lets the sound hip take over the trunk in prosthetic stance** (optional): the part of the
  residual stance hip's torque beyond its strength, times
  :attr:`ReactiveGains.sound_hip_trunk_share`, is added to the sound hip (in pre-swing, its
  foot still down, or in swing), so that the trunk still gets its torque from the stronger
  side, as transfemoral users shift the trunk's work to the intact side. Off (0) in the
  defaults. Measured (ROBUST_TREADMILL_GAINS, level ground, no handrail): TF1 and TF2 fall
  within 3.2 s on every seed, the trunk pitching forward over a prosthetic knee that
  buckles (landing at 28-43 deg, flexing to 64-72 deg under the motor's 80 Nm); given the
  sound hip's strength (2.5 Nm/kg against TF1's 1.375) for the first 0.15 s of prosthetic
  stance only, TF1 (seed 0) and TF2 (seeds 0, 1) walk 20 s, and in any other phase it does
  not help. There TF1's residual hip asked a median 140 Nm (the trunk's share -58 Nm, the
  knee guard up to -181 Nm) while the trailing sound hip, its foot still down, gave 4 Nm.
  A search with the three level-ground fields (benchmarks/fit_reactive_person.py from
  ROBUST_TREADMILL_GAINS, 2026-12-21, ten generations; cases TF1, TF2, AB1, AB2 level ground
  and TF1, AB2 treadmill) found gains with which, at a share of 0.8, TF1 walks level ground
  120 s on seeds 0-2 (with the share at 0 it falls at 3.0 and 3.2 s on seeds 0 and 2), but
  AB2's treadmill falls at 4.2 s on seeds 1 and 2; at 0.7 every treadmill case walks 120 s
  and TF1's level ground 39-94 s. So no gain set is named for it yet.
* **Slows down by leaning back** (optional): the trunk's lean target drops by
  :attr:`ReactiveGains.lean_speed_gain` per m/s the pelvis is faster than the speed target
  (and rises when slower), SIMBICON's speed control by trunk lean, which the handrail does
  for the person on the treadmill. Off (0) in the defaults. Measured: without the handrail
  TF1's pelvis speeds up 1.0 -> 2.0 m/s in three strides before it falls (its sound stance
  in flight 0.45 of the time), AB1's (seed 0) slows to 0.3 m/s before it falls at 8.7 s.
* **Steps short with the sound leg** (optional): the sound swing hip's torque is at most
  :attr:`ReactiveGains.sound_swing_hip_limit` times the residual hip's strength, since the
  weak residual stance hip must react it on the pelvis: the shorter, slower sound step of
  transfemoral users. Unlimited (inf) in the defaults. Measured: in TF1's prosthetic stance
  the residual hip saturates (110 Nm) when the sound swing hip pulls its thigh forward
  with its whole 200 Nm before landing.
* **Comes down off the vault once the prosthetic knee is straight** (optional): the sound
  ankle's vault ends before :attr:`ReactiveGains.vault_s` once the prosthetic knee, after the
  residual lift, has extended below :attr:`ReactiveGains.vault_end_knee`: the vault is for the
  clearance of a flexed knee, and a transfemoral user lowers the sound heel, and so the
  prosthetic foot, as soon as the knee is straight. Off (-inf) in the defaults. Measured with
  ACCEPTANCE_WEIGHTED_GAINS on AB2's treadmill walk (seed 0, 12 s): in every other swing the
  knee reaches 0-3 deg 0.30-0.39 s into the prosthetic swing, but the foot lands only 0.50-0.53
  s into it, once the vault (vault_s 0.46 s) has ended and the pelvis has come down (0.99 ->
  0.86 m in one), the knee re-flexed to 5-10 deg by then under gravity and the soft SWE
  impedance; in the others the thigh retracts at the end of the lift and the knee never
  extends (landing at 22-27 deg). A fixed shorter vault (vault_s 0.35-0.38) lengthened
  the treadmill stance to 0.57-0.60 but shortened AB2's level-ground swing peak to 41 deg or
  fell (TF2's level ground at 3.3 s with 0.35).
* **Ends the residual lift once the shank swings forward** (optional): the residual lift goes on
  past :attr:`ReactiveGains.residual_lift_s`, at most :attr:`ReactiveGains.residual_lift_hold_s`
  longer, while the prosthetic shank still swings backward (its world-frame rate, the thigh's
  less the knee's, below 0). The terminal-swing hip extension with which transfemoral users
  straighten a passive knee decelerates the thigh so that the shank swings on forward: it can
  only do that once the shank swings forward; applied to a shank still swinging back it pulls the
  whole limb back. Off (0) in the defaults. Measured with TERMINAL_EXTENSION_GAINS on AB2's
  treadmill walk (seed 0, 20 s): the strides alternate. In one kind the toe leaves with the thigh
  16 deg behind the vertical, the knee peaks (62 deg) 0.12 s into the swing, at the lift's end
  (0.233 s) the shank swings forward at 405 deg/s and the knee straightens 0.32 s in. In the other
  (after a prosthetic stance that stalls, below) the toe leaves with the thigh 23 deg forward, the
  knee still flexes at the lift's end (63 deg, the shank swinging back at 75 deg/s), and the
  lift's end pulls the thigh back 37 -> 13 deg while the knee only comes to 22-30 deg, the foot
  landing under the hip. The stall follows a straight-knee landing 25 deg ahead at 0.95 m/s: the
  knee yields 1 -> 29 deg under STF while the knee guard acts only past knee_guard_from (16 deg),
  the thigh rotates forward 25 -> 32 deg, the pelvis slows to 0 m/s and the sound foot lands
  behind the hip. The hold alone (0.1 s) leaves that swing's landing knee at 26.6 deg (its lift now
  ends at 0.29 s, at 38 deg of thigh) and the alternation stays; LIFT_HOLD_GAINS (a search from
  TERMINAL_EXTENSION_GAINS with it) lowers the summed acceptance distance of the 24 cases, not the
  treadmill knee at heel strike.
* Hip torques saturate at the person's strength: :attr:`ReactiveGains.hip_strength_nm_per_kg`
  of body mass for the sound hip, times the residual limb's length fraction for a
  transfemoral residual hip (a shorter lever and less muscle).

Angles [rad], world-frame thigh angles positive forward (the hip joints of the
free-trunk model turn relative to an upright pelvis link, so their angles are the
thighs' from the vertical), trunk lean positive forward.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from enum import IntEnum

# The sound knee's passive extension stop: without it the straight stance knee of the first
# trials hyperextended by 6-8 deg under the stance hip's torque.
KNEE_STOP_NM_PER_RAD, KNEE_STOP_NMS_PER_RAD = 2000.0, 20.0


class LegState(IntEnum):
    STANCE = 0
    PRE_SWING = 1  # the other foot has landed, this one is still down
    SWING = 2


@dataclass(frozen=True, slots=True)
class ReactiveGains:
    """What the reactive person does; stiffnesses per body mass [Nm/rad/kg], times [s].

    Damping of a joint is its stiffness times its damping time.

    The defaults are the longest walk of a random search (114 draws, uniform over
    plausible ranges of the fifteen values swing_hip to ankle_stiffness, scored by seconds
    walked on AB1's treadmill walk at the published default impedance, nothing else):
    13 s before a fall. Rounded to two digits it fell after 3 s: the basin is narrow, as the
    prototype's was. It is not a gait yet: strides of 0.7 s against 1.35 s, and the
    prosthetic foot's contact chatters (benchmarks/plant_physiology.py prints the numbers).
    """

    lean_target: float = 0.024  # trunk lean [rad], slightly forward as in slow walking
    trunk_stiffness: float = 6.489
    trunk_damping_time: float = 0.25
    swing_hip: float = 0.295  # the swing thigh's world-frame target [rad] with d = 0, v = v_target
    c_d: float = 0.053  # [rad/m]
    c_v: float = 0.462  # [rad/(m/s)]
    hip_stiffness: float = 9.652
    hip_damping_time: float = 0.1
    pre_swing_hip_gain: float = 0.495  # of the swing hip's PD while the foot is still down
    min_swing_s: float = 0.27  # a touch before this is a scuff, not a landing
    early_swing_s: float = 0.272  # the sound knee flexes this long into swing, then extends
    stance_knee: float = 0.169
    swing_knee_early: float = 1.153
    swing_knee_late: float = 0.05
    knee_stiffness: float = 5.0
    knee_damping_time: float = 0.06
    stance_ankle: float = 0.0
    push_off_ankle: float = -0.175
    vault_ankle: float = -0.367
    vault_s: float = 0.25  # the first part of the prosthetic swing, while its knee is flexed
    swing_ankle: float = 0.369
    ankle_stiffness: float = 9.545
    ankle_damping_time: float = 0.02
    hip_strength_nm_per_kg: float = 2.5
    weight_shift_s: float = 0.0  # [s] trailing sound knee and ankle held at stance after the other foot lands
    knee_guard: float = 0.0  # [Nm/rad/kg] residual-hip extension per rad of stance-knee flexion
    knee_guard_from: float = 0.26  # prosthetic knee flexion [rad] above which the hip guards it
    contact_on_n: float = 50.0
    contact_off_n: float = 20.0
    residual_swing_lift: float = 0.0  # [rad] residual-hip target above placement early in swing
    residual_lift_s: float = 0.0  # [s] of prosthetic swing with the lifted target
    swing_knee_guard: float = 0.0  # [Nm/rad/kg] residual-hip extension per rad of late-swing knee flexion
    pre_swing_hip_limit: float = math.inf  # [Nm/kg] the pre-swing hip's flexion/extension torque at most
    loading_response_s: float = 0.0  # [s] of sound stance after its landing with the loading-response knee
    loading_knee: float = 0.3  # [rad] the sound knee's target in loading response
    loading_knee_stiffness: float = 2.0  # [Nm/rad/kg] the sound knee's stiffness in loading response
    loading_knee_damping_time: float = 0.15  # [s] its damping time then
    loading_ankle_stiffness: float = 2.0  # [Nm/rad/kg] the sound ankle's, to a flat foot, then
    late_swing_knee_damping_scale: float = 1.0  # the late-swing sound knee's damping, times its own
    sound_hip_trunk_share: float = 0.0  # the sound hip adds this of the residual stance hip's excess
    lean_speed_gain: float = 0.0  # [rad/(m/s)] lean target lowered per m/s above the speed target
    sound_swing_hip_limit: float = math.inf  # the sound swing hip's torque at most [residual hip strengths]
    max_pre_swing_s: float = math.inf  # [s] of pre-swing after which the leg swings, its foot down or not
    # [rad] the vault ends, before vault_s, once the prosthetic knee past the residual lift is
    # extended below this (-inf: at vault_s only)
    vault_end_knee: float = -math.inf
    # [s] the residual lift goes on past residual_lift_s, at most this long, while the prosthetic
    # shank still swings backward (0: it ends at residual_lift_s)
    residual_lift_hold_s: float = 0.0


# The first seed-robust basin: AB1 on the treadmill walks 30 s without a fall on noise seeds
# 0-4, and 120 s on seeds 0 and 1 (the defaults: 13.1, 3.1, 1.3, 8.6, 9.0 s), stride 1.52 s,
# CV 3.2 %. It is not a physiological gait: the prosthetic stance lasts 0.31 of the stride
# (goal 0.58-0.70), the swing peak is 18 deg, the sound foot lands at 3.9 BW and the handrail
# carries 77 N (benchmarks/plant_physiology.py --reactive-gains ab1_treadmill), and every
# other subject and task falls within 0.8-3 s. Found on 2026-12-20 by
#   benchmarks/fit_reactive_person.py --out fit1.json  (best of 12 generations: generation 2)
#   benchmarks/fit_reactive_person.py --out fit2.json --start fit1.json --sigma 0.5
# (its default cases: AB1 treadmill seeds 0-2 and TF1 treadmill seed 0, 20 s; cost 1.055 at
# the defaults, 0.564 here, generation 1 of the second run), rounded to 4 decimals, which
# still walks. The first run searched 20 gains (weight_shift_s came after), so a rerun takes
# another path.
AB1_TREADMILL_GAINS = ReactiveGains(
    lean_target=0.0409, trunk_stiffness=8.5175, trunk_damping_time=0.1788, swing_hip=0.4183,
    c_d=0.1126, c_v=0.3797, hip_stiffness=10.8603, hip_damping_time=0.1705, pre_swing_hip_gain=0.3563,
    min_swing_s=0.2653, early_swing_s=0.3736, stance_knee=0.2304, swing_knee_early=1.2105,
    knee_stiffness=4.933, push_off_ankle=-0.2083, vault_ankle=-0.2654, vault_s=0.3417,
    swing_ankle=0.3979, ankle_stiffness=12.4241, weight_shift_s=0.0012, knee_guard=5.4629,
)


# The second basin, with the residual hip's swing strategy (residual_swing_lift,
# residual_lift_s, swing_knee_guard) and the search cost of physiology (stance fraction,
# sound GRF humps, handrail force, knee shape against Schwartz, stride CV; survival first).
# AB1 on the treadmill walks 120 s on noise seeds 0, 1 and 2: prosthetic stance 0.56 of the
# stride, swing peak 45 deg at 74 %, stance maximum 20 deg, r 0.83 / RMS 10.4 deg against
# Schwartz, sound GRF humps 1.64 / 1.29 BW (AB1_TREADMILL_GAINS: 0.31, 18 deg at 52 %,
# 38 deg, -0.34 / 22.3 deg, 3.96 / 1.85 BW). What it is not: a normative stride (0.97 s
# against 1.35 s; CV 8-10 % against 1-5 %), pre-swing flexion (toe-off knee 15 deg
# against >= 25), free walking (68 N on the handrail, about as much as before), an upright
# trunk (lean target 8.8 deg), nor a gait of the other cases: AB2's treadmill walk 120 s on
# seed 0 but 2 s on seed 1, AB1 level ground and TF1 treadmill fall within 3 s
# (benchmarks/plant_physiology.py --persons reactive --reactive-gains ab1_treadmill_swing
# prints the table). Found on 2026-12-20 by
#   benchmarks/fit_reactive_person.py --out fitB.json --start start.json --sigma 0.5 --seed 2
#       --cases AB1:treadmill:0 AB1:treadmill:1 AB1:treadmill:2
# (start.json: AB1_TREADMILL_GAINS with residual_swing_lift 0.2, residual_lift_s 0.2,
# swing_knee_guard 2.0, cost 1.49; here 0.072 at generation 3, 20 s per case), rounded to
# 4 decimals, which still walks.
AB1_TREADMILL_SWING_GAINS = ReactiveGains(
    lean_target=0.1533, trunk_stiffness=8.2345, trunk_damping_time=0.1734, swing_hip=0.3908,
    c_d=0.0, c_v=0.3856, hip_stiffness=9.8045, hip_damping_time=0.164, pre_swing_hip_gain=0.3578,
    min_swing_s=0.2521, early_swing_s=0.4124, stance_knee=0.1793, swing_knee_early=1.2822,
    knee_stiffness=6.2435, push_off_ankle=-0.0724, vault_ankle=-0.2832, vault_s=0.3893,
    swing_ankle=0.4705, ankle_stiffness=10.7812, weight_shift_s=0.0258, knee_guard=3.6949,
    residual_swing_lift=0.3088, residual_lift_s=0.2072, swing_knee_guard=2.2398,
)

# The first basin of every subject's treadmill walk: AB1, AB2, TF1 and TF2 on the treadmill
# walk 120 s (noise seed 0; AB2 also seed 1), prosthetic stance 0.53-0.55 of the stride,
# swing peak 41-57 deg at 68-70 %, stance maximum 18-21 deg, r 0.72-0.94 / RMS 6.9-12.5 deg
# against Schwartz, sound GRF humps 1.2-1.9 / 1.4-1.5 BW. What it is not: a normative
# stride (1.03-1.10 s against 1.35 s; CV 4-17 % against 1-5 %), pre-swing flexion (toe-off
# knee 11-21 deg against >= 25), stance quite long enough (0.53-0.55 against 0.58-0.70),
# free walking (47-66 N on the handrail), an upright trunk (lean target 8.7 deg), nor a
# level-ground walk: without the handrail every subject falls within 4 s
# (benchmarks/plant_physiology.py --persons reactive --reactive-gains treadmill prints the
# table). Found on 2026-12-20 by
#   benchmarks/fit_reactive_person.py --out fitC.json --start swing.json --sigma 0.3 --seed 3
#       --cases AB1:treadmill:0 AB2:treadmill:1 TF1:treadmill:0 TF2:treadmill:0
# (swing.json: AB1_TREADMILL_SWING_GAINS, cost 2.35 on these cases, where AB2, TF1 and TF2
# fell in 2-10 s; here 0.064, generation 1, 20 s per case), rounded to 4 decimals, which
# still walks 120 s in each of those four cases.
TREADMILL_GAINS = ReactiveGains(
    lean_target=0.1514, trunk_stiffness=8.3834, trunk_damping_time=0.1841, swing_hip=0.372,
    c_d=0.179, c_v=0.4394, hip_stiffness=9.7474, hip_damping_time=0.1593, pre_swing_hip_gain=0.3433,
    min_swing_s=0.2544, early_swing_s=0.4121, stance_knee=0.1866, swing_knee_early=1.3168,
    knee_stiffness=6.8583, push_off_ankle=-0.0449, vault_ankle=-0.2858, vault_s=0.3951,
    swing_ankle=0.4612, ankle_stiffness=10.4289, weight_shift_s=0.0217, knee_guard=4.8414,
    residual_swing_lift=0.3685, residual_lift_s=0.202, swing_knee_guard=2.3157,
)

# The first basin with level-ground walks: on noise seed 0, AB1 and AB2 walk level ground
# 120 s without a handrail (prosthetic stance 0.58-0.59, swing peak 65-67 deg at 76 %, r
# 0.89-0.91 / RMS 8.7-10.2 deg against Schwartz, stride CV 1.1-1.3 %), and the treadmill is
# seed-robust: AB1, TF1 and TF2 walk it 120 s on seeds 0-2, AB2 on seeds 1-2 (stance
# 0.54-0.56, r 0.94-0.97, RMS 6.4-7.4 deg, sound GRF humps 1.2-1.6 / 1.5 BW). What it is not:
# level-ground robust (AB1 and AB2 fall within 2-5 s on seeds 1 and 2; TF1 and TF2 fall on
# level ground within 3 s on seed 0; AB2's treadmill walk falls at 5.8 s on seed 0), a soft
# level-ground landing (the sound leg's first GRF hump 3.4 BW against 0.9-1.4), pre-swing
# flexion (toe-off knee 12-22 deg against >= 25), a stance maximum of 5-20 deg (19-31 deg),
# a normative treadmill stride (1.05-1.11 s against 1.35 s; CV 4-8 % against 1-5 %), free
# treadmill walking (50-72 N on the handrail) or an upright trunk (lean target 8.7 deg)
# (benchmarks/plant_physiology.py --persons reactive --reactive-gains both_tasks prints the
# seed-0 table). Found on 2026-12-20 by
#   benchmarks/fit_reactive_person.py --out fitD.json --start treadmill.json --sigma 0.3 --seed 4
#       --cases AB1:treadmill:1 TF1:treadmill:2 AB1:level_ground:0 TF2:level_ground:0
# (treadmill.json: TREADMILL_GAINS, cost 2.30 on these cases; here 1.04 at generation 1:
# TF2's level-ground walk falls at 1.8 s, the other three walk 20 s), rounded to 4 decimals,
# which still walks.
BOTH_TASKS_GAINS = ReactiveGains(
    lean_target=0.1522, trunk_stiffness=8.6834, trunk_damping_time=0.1602, swing_hip=0.3886,
    c_d=0.1414, c_v=0.3681, hip_stiffness=9.3588, hip_damping_time=0.1647, pre_swing_hip_gain=0.3583,
    min_swing_s=0.2372, early_swing_s=0.4214, stance_knee=0.1853, swing_knee_early=1.3359,
    knee_stiffness=7.0078, push_off_ankle=-0.0727, vault_ankle=-0.2774, vault_s=0.386,
    swing_ankle=0.4983, ankle_stiffness=10.8629, weight_shift_s=0.0129, knee_guard=4.8691,
    residual_swing_lift=0.3701, residual_lift_s=0.2044, swing_knee_guard=1.953,
)

# The first basin in which every subject walks the treadmill on every seed: AB1, AB2, TF1 and
# TF2 walk it 120 s on noise seeds 0, 1 and 2 (BOTH_TASKS_GAINS: AB2 falls at 5.8 s on seed 0),
# and AB1 on seed 1 and AB2 on seed 0 walk level ground 120 s without a handrail (stance
# 0.58-0.59, r 0.90-0.92, CV 0.8-0.9 %). On the treadmill (seed 0): prosthetic stance
# 0.547-0.559, swing peak 44.6-57.7 deg at 70-72 %, stance maximum 19.5-25 deg at 10-12 %, r
# 0.92-0.97 / RMS 6.5-8.3 deg against Schwartz, stride CV 4.0-5.0 % for AB2 and TF2 (AB1 7.6 %,
# TF1 6.7 %), and TF2's sound GRF humps 1.01 / 1.26 BW (AB1 1.72 / 1.45, AB2 1.91 / 1.93, TF1
# 1.40 / 1.50). What it is not: level-ground robust (AB1 falls at 8.7 s on seed 0, where
# BOTH_TASKS_GAINS walks, and at 4.3 s on seed 2; AB2 within 2.3 s on seeds 1 and 2; TF1 and
# TF2 within 3 s on every seed), pre-swing flexion (toe-off knee 11-17 deg on the treadmill,
# 21-23 on level ground, against >= 25), a treadmill stance of 0.58-0.70, a soft level-ground
# landing (first sound GRF hump 3.4 BW), a normative stride (1.07-1.11 s against 1.35 s), free
# treadmill walking (53-72 N on the handrail) or an upright trunk (lean target 8.7 deg). Its
# pre_swing_hip_limit (2.55 Nm/kg) lies above every hip's strength, so it does not act
# (benchmarks/plant_physiology.py --persons reactive --reactive-gains robust_treadmill
# --seeds 0 1 2 prints the table). Found on 2026-12-21 by
#   benchmarks/fit_reactive_person.py --out fitE.json --start both.json --sigma 0.3 --seed 5
#       --cases AB1:treadmill:0 TF1:treadmill:0 AB2:treadmill:0 AB1:level_ground:1
#               AB2:level_ground:0 TF1:level_ground:0
# (both.json: BOTH_TASKS_GAINS with pre_swing_hip_limit 2.5, cost 1.43 on these cases; here
# 0.694, the best of generation 4; stopped after 8; 20 s per case: TF1's level ground falls at 2.9 s, the
# other five walk 20 s), rounded to 4 decimals. Generation 6's best (0.691) walked fewer
# cases 120 s (AB2's treadmill fell at 1.9 s on seeds 1 and 2, AB1's level ground at 11 s on
# seed 0), so it is not the one kept.
ROBUST_TREADMILL_GAINS = ReactiveGains(
    lean_target=0.1518, trunk_stiffness=7.9134, trunk_damping_time=0.1903, swing_hip=0.3799,
    c_d=0.1735, c_v=0.3741, hip_stiffness=8.9845, hip_damping_time=0.1575, pre_swing_hip_gain=0.3792,
    min_swing_s=0.2396, early_swing_s=0.4292, stance_knee=0.1878, swing_knee_early=1.3113,
    knee_stiffness=6.4949, push_off_ankle=-0.0985, vault_ankle=-0.2699, vault_s=0.3917,
    swing_ankle=0.5153, ankle_stiffness=10.4339, weight_shift_s=0.0034, knee_guard=4.2787,
    residual_swing_lift=0.3942, residual_lift_s=0.2048, swing_knee_guard=2.2562, pre_swing_hip_limit=2.5536,
)


# The first set that lands the sound leg softly (the loading response and late-swing knee damping
# above) and walks level ground: on noise seed 0 every treadmill case and AB1's and AB2's level
# ground walk 120 s. Level ground: prosthetic stance 0.61, toe-off knee 27.6-30.2 deg (>= 25
# met), stride CV 1.2-1.9 %, r 0.94 / RMS 7.8 deg against Schwartz (AB1), first sound GRF hump
# 1.6-1.8 BW (ROBUST_TREADMILL_GAINS 3.4); treadmill: stance 0.562-0.584, toe-off knee 19.7-24.3
# deg, CV 1.2-1.9 % (TF1 7.3 %), first hump 1.21-1.70 BW; the sound foot lands at 1.0-1.7 m/s
# (3.4-3.8 before), its force peaking 80-100 ms after contact (within 3 ms before). What it is
# not: seed-robust (TF1 and TF2 fall on the treadmill at 1.6 s on seeds 1 and 2, AB1 at 25.8 s
# on seed 1; TF1 and TF2 fall on level ground), a soft enough landing (flights remain on the
# treadmill, about 1.8 a second, where the loading response hands over to the stiff stance
# knee), a stance flexion after heel strike (the prosthetic knee lands flexed: the maximum
# sits at 0-8 % of the cycle, 27.5 deg on AB1's level ground), toe clearance (-9 to -13 mm, the
# foot scuffs), a swing peak of 45-65 deg (44.8-48.9 on the treadmill, 70.5 on AB1's level
# ground), free treadmill walking (60-83 N on the handrail). Kept at full precision: rounded
# to 4 decimals, TF1's seed-0 treadmill walk fell at 30.1 s. Found on 2026-12-21 by
#   benchmarks/fit_reactive_person.py --out fitL.json --start start.json --sigma 0.3 --seed 6
#       --cases AB1:treadmill:0 AB2:treadmill:0 TF1:treadmill:0 TF2:treadmill:0
# (start.json: ROBUST_TREADMILL_GAINS with the six landing fields; cost 1.416 there, 0.0523 here,
# the best of generation 9, 20 s per case). Its seed-0 table:
#   benchmarks/plant_physiology.py --persons reactive --reactive-gains soft_landing
SOFT_LANDING_GAINS = ReactiveGains(
    lean_target=0.1672094679501302, trunk_stiffness=7.080462992371059, trunk_damping_time=0.15777619219056305,
    swing_hip=0.34015895380996963, c_d=0.3273961175909763, c_v=0.2536706705467173,
    hip_stiffness=9.604296053918038, hip_damping_time=0.12889147713551807,
    pre_swing_hip_gain=0.3631259699653617, min_swing_s=0.2319303888472982, early_swing_s=0.4158269013633391,
    stance_knee=0.21323887873166508, swing_knee_early=1.1908113334827692, knee_stiffness=5.741797609840171,
    push_off_ankle=-0.11166187080517861, vault_ankle=-0.2567301448742132, vault_s=0.4197973318884131,
    swing_ankle=0.5184237919393518, ankle_stiffness=9.962792259947463, knee_guard=4.759385097182577,
    residual_swing_lift=0.3830918235814529, residual_lift_s=0.20942803802515156,
    swing_knee_guard=2.457911988748601, pre_swing_hip_limit=2.4123964737849213,
    loading_response_s=0.07576581374396137, loading_knee=0.29241289766016537,
    loading_knee_stiffness=3.628965934001442, loading_knee_damping_time=0.14237019380972687,
    loading_ankle_stiffness=6.818331947170228, late_swing_knee_damping_scale=2.174575380486554,
)


# SOFT_LANDING_GAINS whose trailing leg swings after 0.2 s of pre-swing (max_pre_swing_s above), every
# other value the same. Where SOFT_LANDING_GAINS falls at 1.6 s (TF1 and TF2 on the treadmill,
# seeds 1 and 2) the first prosthetic pre-swing lasted 0.42 s, the foot dragging; with the limit
# the leg swings at 0.2 s and the walk goes on. Of the 24 cases (AB1, AB2, TF1, TF2 x treadmill,
# level ground x noise seeds 0-2), 120 s each, SOFT_LANDING_GAINS walks 10 and these 18, every one
# of the 10 among them (AB1's treadmill on seed 1, AB1's level ground on seed 2 and AB2's on
# seeds 1-2 also walk now); TF1 and TF2 still fall on level ground (2.4-2.5 and 0.5 s). After the
# first two steps the limit swings 0-2 % of the AB and TF2 pre-swings and 8-12 % of TF1's sound pre-swings
# (60 s walks). AB1's fall at 25.8 s on seed 1 was the same: a prosthetic pre-swing of 1.27 s.
# Limits of 0.15 and 0.25 s walked 15 and 17 of the 24 (0.15 cuts TF1's sound pre-swings, which
# last up to 0.23 s, and TF1's treadmill falls at 52-75 s). Where both walk, the gait is
# SOFT_LANDING_GAINS's (treadmill stance 0.562-0.585, toe-off knee 19.7-24.2 deg, CV 1.5-2.2 %,
# TF1 6.3-7.2 %; AB1's and AB2's level ground 0.61, 27.6-30.2 deg, CV 1.7-1.8 %) but for AB2's
# treadmill on seed 1: CV 9.2 % against 1.3 %, one stride at 3.9 s split by a 0.11 s re-contact.
# The table:
#   benchmarks/plant_physiology.py --persons reactive --reactive-gains pre_swing_limit --seeds 0 1 2
PRE_SWING_LIMIT_GAINS = dataclasses.replace(SOFT_LANDING_GAINS, max_pre_swing_s=0.2)


# PRE_SWING_LIMIT_GAINS searched with the sound hip's share of the residual hip's excess (the
# level-ground mechanism above, sound_hip_trunk_share clipped to 0.7-0.8): the first set that walks
# TF1's level ground with the soft landing, and TF2's on seed 0. Of the 24 cases (as above, 120 s)
# it walks 22, every one of PRE_SWING_LIMIT_GAINS's 18 and TF1's level ground on seeds 0-2 and
# TF2's on seed 0; TF2's level ground falls at 18.4 and 15.1 s on seeds 1 and 2. Found on
# 2026-12-21 by two searches (20 s, then 30 s per case):
#   benchmarks/fit_reactive_person.py --out fitP.json --start pre_swing_limit
#       --set sound_hip_trunk_share=0.75 --bound sound_hip_trunk_share=0.7:0.8 --sigma 0.3 --seed 7
#       --cases TF1:treadmill:1 TF1:treadmill:2 TF2:treadmill:1 TF2:treadmill:2 AB1:treadmill:1
#               AB1:treadmill:2 AB2:treadmill:1 TF1:level_ground:0 TF1:level_ground:1
#               TF2:level_ground:0 AB1:level_ground:2
#   (cost 1.081 at the start, where the three level-ground cases fall within 2.7 s; 0.219, the best
#   of generation 13, stopped after 13: TF1's level ground 120 s on seeds 0-2 but TF1's treadmill
#   falling at 51.7 and 28.6 s on seeds 0 and 1, so not kept), then
#   benchmarks/fit_reactive_person.py --out fitQ.json --start fitP.json --bound
#       sound_hip_trunk_share=0.7:0.8 --sigma 0.15 --popsize 8 --seed 8 --seconds 30
#       --cases TF1:treadmill:0 TF1:treadmill:1 TF1:treadmill:2 TF2:treadmill:1 TF2:treadmill:2
#               AB1:treadmill:1 TF1:level_ground:0 TF1:level_ground:2 TF2:level_ground:0
#   (cost 0.361 at the start; 0.0625 here, found in generation 4, stopped there), at full precision.
# Its sound_swing_hip_limit (3.9 residual-hip strengths) lies above every sound hip's strength, so
# it does not act. What it costs against PRE_SWING_LIMIT_GAINS (120 s, seeds 0-2): treadmill stance
# 0.537-0.558 (0.562-0.585), toe-off knee 19.0-21.6 deg (19.7-24.2), r 0.81-0.88 against Schwartz
# (0.86-0.91); AB1's and AB2's level ground toe-off knee 21.2-23.5 deg (27.6-30.2: below 25 now),
# first sound GRF hump 2.06-2.16 BW (1.62-1.81). Better: treadmill swing peak 49.4-50.5 deg
# (44.5-49.2), CV 0.6-2.9 % (TF1 6.3-7.2). TF1's level ground: stance 0.62, toe-off knee 24.3-24.6
# deg, swing peak 70.8-71.6 deg at 78 %, stance maximum 34-35 deg, r 0.85-0.86 / RMS 12.1-12.7 deg,
# CV 1.0-3.6 %; TF2's (seed 0) is irregular: CV 25.5 %, swing peak 36 deg. The table:
#   benchmarks/plant_physiology.py --persons reactive --reactive-gains shared_trunk --seeds 0 1 2
SHARED_TRUNK_GAINS = ReactiveGains(
    lean_target=0.12902637729640634, trunk_stiffness=8.073393776365691,
    trunk_damping_time=0.1643687552108059, swing_hip=0.3546368864498248, c_d=0.1272030015755508,
    c_v=0.19916331447064628, hip_stiffness=9.33831476824039, hip_damping_time=0.12515877296337044,
    pre_swing_hip_gain=0.24559434350320625, min_swing_s=0.21117453439029682,
    early_swing_s=0.3908706986609989, stance_knee=0.2224604428337233, swing_knee_early=1.1616704422049984,
    knee_stiffness=6.438313354240788, push_off_ankle=-0.11799159203002445, vault_ankle=-0.2783742090717925,
    vault_s=0.4502101755612941, swing_ankle=0.5147058674521667, ankle_stiffness=8.601836316162654,
    weight_shift_s=0.013557462827128976, knee_guard=3.892720049981445, knee_guard_from=0.25021318309756174,
    residual_swing_lift=0.34365769718377764, residual_lift_s=0.22921417338503855,
    swing_knee_guard=2.549499027200218, pre_swing_hip_limit=2.6169942588150477,
    loading_response_s=0.057187539259712754, loading_knee=0.30931827204316176,
    loading_knee_stiffness=4.4165682350798425, loading_knee_damping_time=0.12873036165661655,
    loading_ankle_stiffness=6.188376795641219, late_swing_knee_damping_scale=2.2428397456225406,
    sound_hip_trunk_share=0.7180374691909412, lean_speed_gain=0.09725890980565195,
    sound_swing_hip_limit=3.898389235945444, max_pre_swing_s=0.2,
)



# SHARED_TRUNK_GAINS searched with more weight on issue 19's acceptance terms: the first set that
# walks all 24 cases (AB1, AB2, TF1, TF2 x treadmill, level ground x noise seeds 0-2) for 120 s,
# TF2's level ground on seeds 1 and 2 too (SHARED_TRUNK_GAINS: 18.4 and 15.1 s). Why the search
# needed it: with the default cost a treadmill prosthetic stance of 0.54 instead of 0.58 costs
# 0.007, a fall at 19 of 20 s 0.15, and the handrail's term (2.0-2.3 on each treadmill case, no
# acceptance range) outweighs every acceptance term. Measured first (SHARED_TRUNK_GAINS, 20 s):
# max_pre_swing_s does not end the treadmill prosthetic stance (its pre-swings last 0.075-0.095 s,
# ended by the foot unloading; contact_off_n 8 N instead of 20 changes nothing); the stance is
# short because the prosthetic swing is long (AB2: 0.53 s against the sound 0.46 s and the
# level-ground prosthetic swing's 0.40 s) and the prosthetic knee lands flexed (14 deg, its stance
# maximum at 0 %); on level ground the knee lands at 13-15 deg and flexes to 20-22 deg (AB2), and
# the sound foot leaves before the prosthetic one lands (sound pre-swing 0.001 s). One gain at a
# time moved little or fell: loading_response_s 0.1 s (0.057) lowered AB1's level-ground first
# hump 2.16 -> 1.51 BW and raised its toe-off knee 23.4 -> 25.7 deg, but TF2's level ground fell
# at 2.5 s (seed 1); swing_knee_guard 5 (2.5) lengthened AB2's treadmill stance 0.537 -> 0.573 at
# a CV of 7.4 %. Found on 2026-12-21 by two searches (20 s per case):
#   benchmarks/fit_reactive_person.py --out fitA.json --start shared_trunk
#       --bound sound_hip_trunk_share=0.7:0.8 --sigma 0.3 --popsize 10 --seed 19 --gait-weight 1.0
#       --cases AB2:treadmill:0 TF2:treadmill:0 TF1:treadmill:1 AB1:treadmill:2 AB1:level_ground:0
#               TF1:level_ground:0 TF2:level_ground:1 TF2:level_ground:2
#   (cost 0.440 at the start; 0.316, the best of generation 3, stopped after 6), then
#   benchmarks/fit_reactive_person.py --out fitB.json --start fitA.json
#       --bound sound_hip_trunk_share=0.7:0.8 --sigma 0.2 --popsize 10 --seed 20 --gait-weight 1.0
#       --term-weight tether=0.25 stance=2 toe_off_knee_deg=3 r=2 --cases (the same eight)
#   (cost 0.282 at the start; 0.224 here, the best of generation 2; stopped after 6, its later
#   best, 0.211 in generation 5, shortened the treadmill stance to 0.51), at full precision.
# Kept by the rule stated before its 120 s runs: it walks every case SHARED_TRUNK_GAINS walks, and
# its summed distance from the acceptance ranges (fit_reactive_person's units, over the 24 cases)
# is smaller: 53.2 -> 45.3. Against SHARED_TRUNK_GAINS (120 s, seeds 0-2), level ground: swing
# peak 57.3-67.0 deg at 72-74 % (32.3-71.6 at 74-78), toe-off knee 21.4-28.5 deg (19.5-24.6; >= 25
# now but for AB2), stance maximum 20.7-27.0 deg (21.1-34.6), first sound hump 1.58-1.78 BW
# (2.00-2.16), r 0.94-0.97 / RMS 4.5-6.6 deg (0.85-0.96 / 8.2-13.4), CV 0.6-4.6 % (1.0-26.2),
# stance 0.591-0.606 (0.603-0.625); treadmill: toe-off knee 21.3-23.8 deg (19.0-21.6), r
# 0.87-0.93 / RMS 7.2-9.9 deg (0.81-0.88 / 9.2-11.1), stance 0.536-0.555 (0.537-0.558, still
# short). Worse on the treadmill: stride CV 6.6-9.1 % (0.6-2.9), first sound hump 1.44-2.39 BW
# (1.24-1.86), second 1.22-1.77 (1.38-1.43). The treadmill CV is every fourth stride short (AB1,
# seed 0, 20 s: 0.91-0.96 s against 1.07-1.11 s); c_v 0.15 (0.24) brings AB1's to 3.4 % and
# AB2's to 2.0 %, but AB2's and TF1's level ground fall at 5.0 and 5.2 s; c_d, lean_speed_gain
# changed alone make it worse, and a third search (cv_pct weighted 3, from this set, two
# generations) did not improve it. The table:
#   benchmarks/plant_physiology.py --persons reactive --reactive-gains acceptance_weighted --seeds 0 1 2
ACCEPTANCE_WEIGHTED_GAINS = ReactiveGains(
    lean_target=0.08943530299858919, trunk_stiffness=7.562023217472545,
    trunk_damping_time=0.15710014285135965, swing_hip=0.35601161232199946, c_d=0.0,
    c_v=0.24021281096958833, hip_stiffness=8.654678933821092, hip_damping_time=0.12782892755364314,
    pre_swing_hip_gain=0.26985145899157265, min_swing_s=0.21634412254530921,
    early_swing_s=0.3567826706196542, stance_knee=0.23194904541296993, swing_knee_early=1.2349071643687728,
    knee_stiffness=5.30494798779728, push_off_ankle=-0.09648824785079317, vault_ankle=-0.2946952689086025,
    vault_s=0.45747291068567897, swing_ankle=0.48644959970442125, ankle_stiffness=8.147857852954674,
    knee_guard=3.4669228139268693, knee_guard_from=0.2521331402600365,
    residual_swing_lift=0.3967563774744171, residual_lift_s=0.23735805117929984,
    swing_knee_guard=2.6553243655539225, pre_swing_hip_limit=2.77236714998682,
    loading_response_s=0.07898668562299864, loading_knee=0.39855949156244264,
    loading_knee_stiffness=4.042208249060901, loading_knee_damping_time=0.11937880788860117,
    loading_ankle_stiffness=7.014688834512061, late_swing_knee_damping_scale=2.129370445580572,
    sound_hip_trunk_share=0.7, lean_speed_gain=0.11896331700716242, sound_swing_hip_limit=3.95976775396561,
    max_pre_swing_s=0.2,
)

# ACCEPTANCE_WEIGHTED_GAINS with the vault ending once the prosthetic knee is straight
# (vault_end_knee), searched. Measured first (ACCEPTANCE_WEIGHTED_GAINS, AB2's treadmill, seed 0):
# the prosthetic foot lands 0.50-0.53 s into its swing, 0.1-0.2 s after the knee reached full
# extension, once the vault has ended and the pelvis has come down, the knee re-flexed to 5-10 deg
# by then (every other swing it never extends: 22-27 deg); its stance maximum sits at 0 % of the
# cycle, the stance fraction is 0.53, the first sound hump 2.0 BW (the ReactivePerson docstring
# has the numbers). vault_end_knee alone (0.09-0.26 rad, 20 s) or a fixed shorter vault
# (vault_s 0.30-0.42) moved the treadmill stance to 0.56-0.61 but shortened AB2's level-ground
# swing peak or fell (TF2's level ground at 3.3 s with vault_s 0.35). Found on 2026-12-21 by two
# searches (20 s per case; the cost weights hump1_bw and cv_pct too, the two largest misses):
#   benchmarks/fit_reactive_person.py --out fitC.json --start acceptance_weighted
#       --set vault_end_knee=0.05 --bound sound_hip_trunk_share=0.7:0.8 --sigma 0.2 --popsize 10
#       --seed 21 --gait-weight 1.0
#       --term-weight tether=0.25 stance=2 toe_off_knee_deg=3 r=2 hump1_bw=2 cv_pct=2
#       --cases AB2:treadmill:0 TF2:treadmill:0 TF1:treadmill:1 AB1:treadmill:2 AB1:level_ground:0
#               TF1:level_ground:0 TF2:level_ground:1 TF2:level_ground:2 AB2:level_ground:0
#   (cost 0.420 at the start; 0.149, the best of generation 5, stopped after 13; at 120 s AB1's and
#   AB2's level ground fell at 4.9 and 5.2 s on seed 2, the other 22 cases walked), then
#   benchmarks/fit_reactive_person.py --out fitD.json --start fitC.json --sigma 0.1 --seed 22
#       (the same bound, weights and cases, and AB1:level_ground:2 AB2:level_ground:2)
#   (cost 1.643 at the start; 0.139 here, the best of generation 3, stopped during 4), at full
#   precision. Without the gate (vault_end_knee -inf) these gains on AB2's treadmill (seed 0, 20 s)
#   give stance 0.532 (0.556), the stance maximum at 0 % (26 %), first hump 2.09 BW (1.14).
# Kept by the rule stated before its 120 s runs: every one of the 24 cases walks 120 s, and the
# summed distance from the acceptance ranges (fit_reactive_person's GAIT_TERMS units, over the 24
# cases) is smaller: 45.33 -> 18.52. Against ACCEPTANCE_WEIGHTED_GAINS (120 s, seeds 0-2),
# treadmill: stance 0.553-0.576 (0.536-0.555, still short of 0.58), first sound hump 1.09-1.77 BW
# (1.44-2.39), stride CV 2.9-5.9 % (6.6-9.1), swing peak 57.2-60.3 deg at 72-76 % (46.9-52.5 at
# 66-70), r 0.93-0.97 / RMS 4.4-7.6 deg (0.87-0.93 / 7.2-9.9), handrail 57-72 N (58-84), knee at
# heel strike 12.5-15.9 deg; level ground: first hump 1.50-1.54 BW (1.58-1.78), toe-off knee
# 24.9-29.2 deg (21.4-28.5; AB2 >= 25 now), knee at heel strike 8.4-10.5 deg. Worse: the treadmill
# stride 0.96-1.02 s (1.03-1.07; normative 1.35), the second treadmill hump 1.32-1.62 BW
# (1.22-1.77), the treadmill stance maximum at up to 40 % of the cycle (AB1, seeds 0 and 1; goal
# before 25 %), TF2's level-ground CV 5.2-6.9 % (1.7-2.8). Still missing: treadmill stance >= 0.58,
# toe-off knee >= 25 deg on the treadmill (20.0-23.7), stance maximum <= 20 deg on level ground
# (21.3-26.2), first hump <= 1.4 BW on level ground. The table:
#   benchmarks/plant_physiology.py --persons reactive --reactive-gains terminal_extension --seeds 0 1 2
TERMINAL_EXTENSION_GAINS = ReactiveGains(
    lean_target=0.08509957944624394, trunk_stiffness=7.659942629812588,
    trunk_damping_time=0.14239300699500632, swing_hip=0.33076985496037375, c_d=0.0,
    c_v=0.1634023073306605, hip_stiffness=7.907934294290793, hip_damping_time=0.12712104207967836,
    pre_swing_hip_gain=0.30394817880033753, min_swing_s=0.21731101806713177,
    early_swing_s=0.33247686518946246, stance_knee=0.24694220333573724, swing_knee_early=1.2772678538372062,
    knee_stiffness=5.021804074058206, push_off_ankle=-0.10360746569107074,
    vault_ankle=-0.3018930390629687, vault_s=0.4664807653890991, swing_ankle=0.46570238364223077,
    ankle_stiffness=7.468222334908764, weight_shift_s=0.008812998849640074, knee_guard=2.8093229693477317,
    knee_guard_from=0.28178969514108426, residual_swing_lift=0.42047435457906296,
    residual_lift_s=0.23314139518561897, swing_knee_guard=2.0589132952818217,
    pre_swing_hip_limit=2.8529278511552563, loading_response_s=0.07519220594720316,
    loading_knee=0.39494458145079425, loading_knee_stiffness=4.604459468021054,
    loading_knee_damping_time=0.07855775280544364, loading_ankle_stiffness=7.1571857845193545,
    late_swing_knee_damping_scale=2.2650214689399504, sound_hip_trunk_share=0.7255287661291696,
    lean_speed_gain=0.11777146827249967, sound_swing_hip_limit=3.780938730184138, max_pre_swing_s=0.2,
    vault_end_knee=0.05571923083057065,
)



# TERMINAL_EXTENSION_GAINS with the residual lift held while the prosthetic shank still swings
# backward (residual_lift_hold_s), searched. Measured first (TERMINAL_EXTENSION_GAINS, 20 s, seed 0;
# the ReactivePerson docstring has the numbers): the treadmill strides alternate. After a swing
# whose knee straightens the foot lands 25 deg ahead at 0.9-1.0 m/s and the prosthetic stance
# stalls (the knee yields to 29-47 deg, the guard acting only past knee_guard_from, 16 deg; the
# pelvis advances 0.09-0.20 m); the next toe-off leaves with the thigh 16-31 deg forward, the knee
# peaks only at the lift's end with the shank still swinging back, the lift's end pulls the limb
# back (thigh 37 -> 13 deg) and the foot lands under the hip at 22-31 deg. Eight 20 s walks (the
# four subjects, both tasks, seed 0), summed distance in fit_reactive_person's units: 7.42 as
# TERMINAL_EXTENSION_GAINS, 6.49 with the hold (0.1 s) alone, 6.29 with knee_guard_from 0.2 alone,
# 5.36 with both (from 0.18 or 0.15: 10.5, 11.5; hold 0.05 or 0.15: 8.7, 5.2). That start walks
# 23 of the 24 cases 120 s (AB1's level ground, seed 1, falls at 6.7 s; summed distance 19.36), so
# it was searched, with the fall among the cases, on 2026-12-21:
#   benchmarks/fit_reactive_person.py --out fitH.json --start terminal_extension
#       --set residual_lift_hold_s=0.1 knee_guard_from=0.2 --bound sound_hip_trunk_share=0.7:0.8
#       --sigma 0.1 --popsize 10 --seed 23 --gait-weight 1.0
#       --term-weight tether=0.25 stance=2 toe_off_knee_deg=3 r=2 hump1_bw=2 cv_pct=2
#       --cases AB1:treadmill:0 AB2:treadmill:0 TF1:treadmill:1 TF2:treadmill:0 AB1:level_ground:0
#               AB1:level_ground:1 AB2:level_ground:2 TF1:level_ground:0 TF2:level_ground:0
#               TF2:level_ground:1
#   (cost 0.422 at the start; 0.148, the best of generation 1, unbeaten to generation 5, stopped
#   during 6), at full precision. Kept by the rule stated before its 120 s runs: every one of the
#   24 cases walks 120 s, and the summed distance from the acceptance ranges falls, 18.52 -> 14.83
#   (first hump 5.80 -> 3.62, second 3.14 -> 1.54, CV 0.70 -> 0.32; worse: stance 2.02 -> 2.18,
#   toe-off knee 1.62 -> 1.88, r 0 -> 0.18). Against TERMINAL_EXTENSION_GAINS (120 s, seeds 0-2):
#   level ground stance maximum 20.8-26.7 deg (21.3-26.2), first hump 1.43-1.51 BW (1.50-1.54),
#   r 0.93-0.97; treadmill first hump 1.35-1.56 BW (1.09-1.77), CV 0.8-4.3 % (2.9-5.9). Worse on the
#   treadmill: the knee lands at 15.1-19.8 deg (12.5-15.9), AB1's r 0.87-0.88 (0.93-0.97, below
#   0.9) with its stance maximum at 0 % of the cycle. The alternation stays (AB2's treadmill, seed
#   0: 9 swings land at 0.0-0.1 deg, 9 at 19.5-33.1 deg): neither field removes the stall. The table:
#   benchmarks/plant_physiology.py --persons reactive --reactive-gains lift_hold --seeds 0 1 2
LIFT_HOLD_GAINS = ReactiveGains(
    lean_target=0.08429185739666147, trunk_stiffness=7.521772221674124,
    trunk_damping_time=0.1498549647772653, swing_hip=0.3108695248104244, c_d=0.004938405951045672,
    c_v=0.15981148632856224, hip_stiffness=8.104054574981035, hip_damping_time=0.12712854532851525,
    pre_swing_hip_gain=0.2811446547427129, min_swing_s=0.21829038953402105,
    early_swing_s=0.3441282886912628, stance_knee=0.24400314901823233,
    swing_knee_early=1.2546675219530383, knee_stiffness=5.16321427528188,
    push_off_ankle=-0.1019747055022829, vault_ankle=-0.30568545081407644, vault_s=0.4762846557225961,
    swing_ankle=0.4361658585187529, ankle_stiffness=7.322539953595522,
    weight_shift_s=0.0060546272657333675, knee_guard=2.150924994432369,
    knee_guard_from=0.2203892519214945, residual_swing_lift=0.4115535545997129,
    residual_lift_s=0.23535578306897206, swing_knee_guard=1.915035747817837,
    pre_swing_hip_limit=2.7055904611589523, loading_response_s=0.07927539288156103,
    loading_knee=0.3950215437301565, loading_knee_stiffness=4.5363944971711145,
    loading_knee_damping_time=0.0711080339812853, loading_ankle_stiffness=7.019958042806056,
    late_swing_knee_damping_scale=2.29840396652132, sound_hip_trunk_share=0.7286716942137837,
    lean_speed_gain=0.10763723711113789, sound_swing_hip_limit=3.8483058026687043, max_pre_swing_s=0.2,
    vault_end_knee=0.05479499278535217, residual_lift_hold_s=0.10755915421585635,
)


class ReactivePerson:
    """The person's controller: joint torques from the body's state, once per step.

    Parameters
    ----------
    mass_kg : float
        Body mass [kg]; the gains are per kg.
    residual_length_fraction : float
        Residual thigh length / sound thigh length (1 for an able-bodied adapter).
    thigh_m, sound_shank_m, pylon_m : float
        Segment lengths [m], for the ankles' positions.
    speed_target : float
        The walking speed the person aims for [m/s].
    gains : ReactiveGains
    """

    SOUND, PROSTHETIC = 0, 1

    def __init__(self, mass_kg: float, residual_length_fraction: float, thigh_m: float,
                 sound_shank_m: float, pylon_m: float, speed_target: float,
                 gains: ReactiveGains = ReactiveGains()) -> None:
        g = gains
        self.gains = g
        self.speed_target = speed_target
        self._thigh, self._shanks = thigh_m, (sound_shank_m, pylon_m)
        self._kp_trunk = g.trunk_stiffness * mass_kg
        self._kd_trunk = self._kp_trunk * g.trunk_damping_time
        self._kp_hip = g.hip_stiffness * mass_kg
        self._kd_hip = self._kp_hip * g.hip_damping_time
        self._kp_knee = g.knee_stiffness * mass_kg
        self._kd_knee = self._kp_knee * g.knee_damping_time
        self._kd_late_swing_knee = self._kd_knee * g.late_swing_knee_damping_scale
        self._kp_loading_knee = g.loading_knee_stiffness * mass_kg
        self._kp_loading_ankle = g.loading_ankle_stiffness * mass_kg
        self._kd_loading_knee = self._kp_loading_knee * g.loading_knee_damping_time
        self._kp_ankle = g.ankle_stiffness * mass_kg
        self._kd_ankle = self._kp_ankle * g.ankle_damping_time
        self._knee_guard = g.knee_guard * mass_kg
        self._swing_knee_guard = g.swing_knee_guard * mass_kg
        self._pre_swing_limit = g.pre_swing_hip_limit * mass_kg
        sound_strength = g.hip_strength_nm_per_kg * mass_kg
        self.hip_strength = (sound_strength, sound_strength * residual_length_fraction)
        self._sound_swing_limit = g.sound_swing_hip_limit * self.hip_strength[1]
        self.reset()

    def reset(self) -> None:
        """Start at the prosthetic heel strike: prosthetic stance, sound pre-swing."""
        self.state = [LegState.PRE_SWING, LegState.STANCE]
        self.time_in_state = [0.0, 0.0]
        self.contact = [True, True]
        self.stance_leg = self.PROSTHETIC
        self._prosthetic_knee_extended = False  # in this prosthetic swing, past the lift (vault_end_knee)
        self._lift_ended = False  # in this prosthetic swing, the residual lift is over (residual_lift_hold_s)

    def update_contacts(self, dt: float, grf_sound: float, grf_prosthetic: float) -> None:
        """Advance the legs' states by ``dt`` [s] on the feet's vertical ground forces [N]."""
        g = self.gains
        state, timer, contact = self.state, self.time_in_state, self.contact
        timer[0] += dt
        timer[1] += dt
        for leg, force in ((0, grf_sound), (1, grf_prosthetic)):
            contact[leg] = force > (g.contact_off_n if contact[leg] else g.contact_on_n)
        for leg in (0, 1):
            other = 1 - leg
            if state[leg] is LegState.SWING and contact[leg] and timer[leg] >= g.min_swing_s:
                state[leg], timer[leg] = LegState.STANCE, 0.0
                self.stance_leg = leg
                if state[other] is LegState.STANCE:
                    state[other], timer[other] = LegState.PRE_SWING, 0.0
            elif state[leg] is LegState.PRE_SWING and (not contact[leg] or timer[leg] >= g.max_pre_swing_s):
                state[leg], timer[leg] = LegState.SWING, 0.0
                if leg == self.PROSTHETIC:
                    self._prosthetic_knee_extended = False
                    self._lift_ended = False

    def torques(self, x: float, vx: float, lean: float, lean_rate: float,
                hips: tuple[float, float], hip_rates: tuple[float, float],
                knees: tuple[float, float], sound_ankle: float, sound_ankle_rate: float,
                sound_knee_rate: float, prosthetic_knee_rate: float = 0.0) -> tuple[float, float, float, float]:
        """Torques [Nm] of the sound hip, the residual hip, the sound knee and the sound ankle.

        ``x``, ``vx``: pelvis position [m] and speed [m/s]; ``lean``, ``lean_rate``: the
        trunk's [rad, rad/s]; ``hips``, ``hip_rates``, ``knees``: (sound, prosthetic).
        """
        g = self.gains
        state, timer = self.state, self.time_in_state
        stance = self.stance_leg
        # Where the stance ankle is, relative to the pelvis.
        shank = hips[stance] - knees[stance]
        d = -(self._thigh * math.sin(hips[stance]) + self._shanks[stance] * math.sin(shank))
        target = g.swing_hip + g.c_d * d + g.c_v * (vx - self.speed_target)
        lean_target = g.lean_target - g.lean_speed_gain * (vx - self.speed_target)
        trunk = self._kp_trunk * (lean_target - lean) - self._kd_trunk * lean_rate
        hip = [0.0, 0.0]
        swing = 1 - stance
        late_swing = False
        if swing == self.PROSTHETIC and state[swing] is LegState.SWING:
            # The shank's world-frame rate is the thigh's less the knee's (flexion positive).
            lifting = timer[swing] < g.residual_lift_s or (
                not self._lift_ended and timer[swing] < g.residual_lift_s + g.residual_lift_hold_s
                and hip_rates[1] - prosthetic_knee_rate < 0.0)
            if lifting:
                target += g.residual_swing_lift
            else:
                self._lift_ended = True
                late_swing = True
        pd = self._kp_hip * (target - hips[swing]) - self._kd_hip * hip_rates[swing]
        if late_swing and knees[1] > 0.0:
            pd -= self._swing_knee_guard * knees[1]
        if state[swing] is LegState.PRE_SWING:
            pd *= g.pre_swing_hip_gain
            pd = min(max(pd, -self._pre_swing_limit), self._pre_swing_limit)
        elif swing == self.SOUND:
            pd = min(max(pd, -self._sound_swing_limit), self._sound_swing_limit)
        hip[swing] = pd
        # A stance foot off the ground (a bounce) cannot carry the trunk's torque: the hip
        # would whip the unloaded leg back. It only damps until the foot is down again.
        hip[stance] = trunk - pd if self.contact[stance] else -self._kd_hip * hip_rates[stance]
        if stance == self.PROSTHETIC and self.contact[stance] and knees[1] > g.knee_guard_from:
            hip[stance] -= self._knee_guard * (knees[1] - g.knee_guard_from)
        if stance == self.PROSTHETIC and g.sound_hip_trunk_share > 0.0:
            limit = self.hip_strength[1]
            hip[0] += g.sound_hip_trunk_share * (hip[1] - min(max(hip[1], -limit), limit))
        for leg in (0, 1):
            limit = self.hip_strength[leg]
            hip[leg] = min(max(hip[leg], -limit), limit)

        sound = state[0]
        kp_knee, kd_knee, kp_ankle = self._kp_knee, self._kd_knee, self._kp_ankle
        if state[1] is LegState.SWING and timer[1] >= g.residual_lift_s and knees[1] < g.vault_end_knee:
            self._prosthetic_knee_extended = True  # the vault has given the clearance it is for
        if sound is LegState.SWING:
            knee_target = g.swing_knee_early if timer[0] < g.early_swing_s else g.swing_knee_late
            if timer[0] >= g.early_swing_s:
                kd_knee = self._kd_late_swing_knee
            ankle_target = g.swing_ankle
        elif sound is LegState.PRE_SWING:
            shifting = timer[0] < g.weight_shift_s
            knee_target = g.stance_knee if shifting else g.swing_knee_early
            ankle_target = g.stance_ankle if shifting else g.push_off_ankle
        elif state[1] is LegState.SWING and timer[1] < g.vault_s and not self._prosthetic_knee_extended:
            # Vaulting: the sound ankle rises on its toes while the prosthesis swings, the
            # clearance a transfemoral user gains so (a planar model cannot hike the hip).
            knee_target, ankle_target = g.stance_knee, g.vault_ankle
        else:
            knee_target, ankle_target = g.stance_knee, g.stance_ankle
        if sound is LegState.STANCE and timer[0] < g.loading_response_s:
            knee_target, kp_knee, kd_knee = g.loading_knee, self._kp_loading_knee, self._kd_loading_knee
            # The foot flat on the ground: the sole's angle hip - knee + ankle at zero.
            ankle_target, kp_ankle = knees[0] - hips[0], self._kp_loading_ankle
        knee = kp_knee * (knee_target - knees[0]) - kd_knee * sound_knee_rate
        if knees[0] < 0.0:
            # The knee's passive extension stop (the model's sound knee has no joint limit).
            knee -= KNEE_STOP_NM_PER_RAD * knees[0] + KNEE_STOP_NMS_PER_RAD * min(sound_knee_rate, 0.0)
        ankle = kp_ankle * (ankle_target - sound_ankle) - self._kd_ankle * sound_ankle_rate
        return hip[0], hip[1], knee, ankle
