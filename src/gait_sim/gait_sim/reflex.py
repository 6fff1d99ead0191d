"""A reflex-based person: Geyer and Herr's muscle-reflex walker on the sound leg and the residual hip.

The alternative to the SIMBICON-style person of :mod:`gait_sim.person` (``Plant(person=
"reflex")``). Nothing here follows a clock, a clip or a joint-angle target: each joint
torque is the sum of muscle-tendon forces times moment arms, and each muscle is
stimulated by delayed sensory feedback (its own force or fibre length, the trunk's lean)
switched by the leg's own foot contact (Geyer and Herr 2010, IEEE TNSRE 18:263; the
constants of H. Geyer's 2006 model files ("G06") and of SCONE's ``ControllerGH2010``;
``shared/reference/gait-models.md`` sections 1 and 7):

* **Muscle-tendon units** (:class:`MuscleSet`): a Hill contractile element (CE) with
  force-length ``f_l = exp(c |(l_CE/l_opt - 1)/w|^3)`` and force-velocity ``f_v``, in series
  with an elastic tendon ``F_SE = F_max ((l_SE/l_slack - 1)/e_ref)^2`` above slack, a
  parallel elastic element beyond ``l_opt`` and a buffer element below ``l_opt (1 - w)``.
  The CE's length is the state: ``f_v`` is solved from the tendon's force and inverted for
  the CE's velocity, integrated once a step. Activation follows stimulation as
  ``dA/dt = (S - A) / tau``, tau 10 ms; stimulation is clipped to [0.01, 1].
* **Moment arms**, G06's: angle-dependent ``r0 cos(phi - phi_max)`` at the ankle and the
  knee, constant at the hip; the unit's length changes by ``rho`` times the integral of its
  moment arm. Geyer's joint angles: ankle 90 deg at a foot square to the shank, increasing
  in plantarflexion; knee and hip 180 deg straight, increasing in extension.
* **Neural delays** (:class:`DelayLine`, a ring buffer of the 1 kHz step): 5 ms for what
  the hip muscles and the trunk balance read, 10 ms at the knee, 20 ms at the ankle.
* **Reflexes** (:class:`ReflexGains`, SCONE-GH's initial values where G06's and SCONE-GH's
  differ). Stance: SOL, GAS and VAS positive force feedback (VAS only while the knee is
  flexed beyond ``vas_knee_off``, and inhibited in double support by the other leg's load
  when this leg trails), TA length feedback less SOL force, and trunk balance on the stance
  hip: ``kp (lean - lean_ref) + kd lean_rate`` drives GLU and HAM (the positive part) or
  HFL (the negative part), scaled by the share of body weight the leg carries.
  Double support, trailing leg: HFL +``swing_init``, GLU -``swing_init``. Swing: HFL length
  feedback plus the trunk's lean at take-off, inhibited by HAM length; HAM and GLU force
  feedback; TA length feedback.
* **Sound leg**: all seven muscles (SOL, TA, GAS, VAS, HAM, GLU, HFL). **Residual hip**: GLU,
  HFL and a hip-only HAM (the transfemoral amputation cuts the knee-crossing part), each
  with ``F_max`` times the residual limb's length fraction: the same scaling the reactive
  person applies to hip strength (a shorter lever and less muscle), so a 0.55 residual
  limb has 55 % of the sound hip's muscle force and the sound hip's moment arms. The
  prosthetic knee is the device's, the prosthetic ankle passive (:class:`gait_sim.plant.Plant`).

Sign conventions at this module's interface are the plant's: hip, knee flexion and ankle
dorsiflexion positive [rad]; the thigh's angle from the vertical positive forward, the
trunk's lean positive forward; torques [Nm] in the same senses.

Everything is scalar Python over lists: the ten units' step written so took 0.69 of the time of
the same arithmetic vectorised with numpy over arrays of ten (372 against 539 us a step, timeit,
on the shared development machine under load; arrays of ten cost numpy's per-call overhead on
each of some forty operations); binding the module's constants to locals then took the muscles'
step from 20 to 12-16 us and the person's from 29 to 18-26 us (timeit, the two versions
interleaved in one process), bit for bit the same torques.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gait_sim.person import KNEE_STOP_NM_PER_RAD, KNEE_STOP_NMS_PER_RAD

# Shared muscle constants (G06 nms_model_MechInit.m).
PRE_STIMULATION = 0.01
ACTIVATION_TIME_S = 0.01
FL_WIDTH = 0.56  # w [l_opt]
FL_RESIDUAL = 0.05  # f_l at l_opt (1 +- w): c = ln 0.05
FL_C = math.log(FL_RESIDUAL)
FV_ECCENTRIC = 1.5  # N: force at high lengthening speed [F_max]
FV_SHAPE = 5.0  # K
TENDON_REF_STRAIN = 0.04  # e_ref: F_SE = F_max at this strain [l_slack]
# Neural delays [s] (G06 = SCONE-GH).
HIP_DELAY_S, KNEE_DELAY_S, ANKLE_DELAY_S = 0.005, 0.010, 0.020
# The plant starts the body 2 mm above the ground: the feet's touches within this time [s]
# are its settling onto the ground, not steps (the prosthetic leg leads, the sound leg trails).
START_SETTLE_S = 0.1

# Muscle-tendon units: (name, F_max [N], l_opt [m], v_max [l_opt/s], l_slack [m]), G06.
SOUND_MUSCLES = (
    ("SOL", 4000.0, 0.04, 6.0, 0.26),
    ("TA", 800.0, 0.06, 12.0, 0.24),
    ("GAS", 1500.0, 0.05, 12.0, 0.40),
    ("VAS", 6000.0, 0.08, 12.0, 0.23),
    ("HAM", 3000.0, 0.10, 12.0, 0.31),
    ("GLU", 1500.0, 0.11, 12.0, 0.13),
    ("HFL", 2000.0, 0.11, 12.0, 0.10),
)
RESIDUAL_MUSCLES = ("GLU", "HFL", "HAM")  # residual hip; its HAM crosses only the hip
MUSCLE_NAMES = tuple(m[0] for m in SOUND_MUSCLES) + tuple(f"{m}_r" for m in RESIDUAL_MUSCLES)
SOL, TA, GAS, VAS, HAM, GLU, HFL, GLU_R, HFL_R, HAM_R = range(len(MUSCLE_NAMES))
# Joints in Geyer's angles: sound ankle, sound knee, sound hip, residual hip.
JOINT_NAMES = ("ankle", "knee", "hip", "hip_r")
ANKLE, KNEE, HIP, HIP_R = range(len(JOINT_NAMES))
# Muscle-joint links, G06: (muscle, joint, sign, r0 [m], phi_max [deg] or None for a constant
# moment arm, phi_ref [deg], rho). sign +1: the muscle turns the joint towards larger
# Geyer angle (plantarflexion, extension). The MTU's length is l_opt + l_slack at phi_ref.
LINKS = (
    (SOL, ANKLE, +1, 0.05, 110.0, 80.0, 0.5),
    (TA, ANKLE, -1, 0.04, 80.0, 110.0, 0.7),
    (GAS, ANKLE, +1, 0.05, 110.0, 80.0, 0.7),
    (GAS, KNEE, -1, 0.05, 140.0, 165.0, 0.7),
    (VAS, KNEE, +1, 0.06, 165.0, 125.0, 0.7),
    (HAM, KNEE, -1, 0.05, 180.0, 180.0, 0.7),
    (HAM, HIP, +1, 0.08, None, 155.0, 0.7),
    (GLU, HIP, +1, 0.10, None, 150.0, 0.5),
    (HFL, HIP, -1, 0.10, None, 180.0, 0.5),
    (GLU_R, HIP_R, +1, 0.10, None, 150.0, 0.5),
    (HFL_R, HIP_R, -1, 0.10, None, 180.0, 0.5),
    (HAM_R, HIP_R, +1, 0.08, None, 155.0, 0.7),
)


# Inverse force-velocity: the largest f_v inverted (the eccentric branch's asymptote, less 1 %).
_FV_ECCENTRIC_SLOPE = 7.56 * FV_SHAPE
_FV_TOP = FV_ECCENTRIC + 0.99 * (FV_ECCENTRIC - 1.0) / _FV_ECCENTRIC_SLOPE


def force_length(l_ce_norm: float) -> float:
    """CE force-length factor at fibre length ``l_ce_norm`` [l_opt]: 1 at 1, 0.05 at 1 +- w."""
    x = abs(l_ce_norm - 1.0) / FL_WIDTH
    return math.exp(FL_C * x * x * x)


def force_velocity(v_norm: float) -> float:
    """CE force-velocity factor at velocity ``v_norm`` [v_max l_opt, shortening negative]."""
    if v_norm < 0.0:
        return (1.0 + v_norm) / (1.0 - FV_SHAPE * v_norm)
    return FV_ECCENTRIC + (FV_ECCENTRIC - 1.0) * (v_norm - 1.0) / (1.0 + _FV_ECCENTRIC_SLOPE * v_norm)


def inverse_force_velocity(f_v: float) -> float:
    """The CE velocity [v_max l_opt] at which :func:`force_velocity` gives ``f_v``, within [-1, 1]."""
    if f_v < 1.0:
        f = max(f_v, 0.0)
        return (f - 1.0) / (1.0 + FV_SHAPE * f)
    g = (min(f_v, _FV_TOP) - FV_ECCENTRIC) / (FV_ECCENTRIC - 1.0)
    return min((1.0 + g) / (1.0 - _FV_ECCENTRIC_SLOPE * g), 1.0)


def tendon_force(l_se: float, l_slack: float) -> float:
    """Series-elastic force [F_max]: ``((l_se/l_slack - 1)/e_ref)^2`` above slack, 0 below."""
    strain = l_se / l_slack - 1.0
    if strain <= 0.0:
        return 0.0
    strain /= TENDON_REF_STRAIN
    return strain * strain


class DelayLine:
    """A fixed delay of whole steps for a list of signals: a ring buffer.

    ``push(x)`` stores this step's signals; ``read(d)`` returns those pushed ``d`` steps
    earlier (``d`` = 0: this step's), or the first pushed list before there are ``d`` of them.

    Parameters
    ----------
    max_delay : int
        Longest delay [steps] that can be read.
    """

    def __init__(self, max_delay: int) -> None:
        self._n = max_delay + 1
        self._buffer: list[list[float]] = []
        self._index = -1

    def push(self, x: list[float]) -> None:
        if self._index < 0:
            self._buffer = [x] * self._n  # before the first push there is no past: hold the first value
            self._index = 0
        else:
            self._index = (self._index + 1) % self._n
            self._buffer[self._index] = x

    def read(self, delay: int) -> list[float]:
        return self._buffer[(self._index - delay) % self._n]


class MuscleSet:
    """The ten muscle-tendon units' state and mechanics, one explicit Euler step at a time.

    Scalar Python over the ten units: faster per step than the same arithmetic vectorised
    with numpy on arrays of ten (measured: 0.69 of its time, gait_sim.reflex's docstring).

    Parameters
    ----------
    f_max_scale : sequence of float, length 10
        Multiplies each unit's G06 ``F_max`` (the residual hip's by its length fraction).
    dt : float
        Step [s].
    """

    def __init__(self, f_max_scale: list[float], dt: float) -> None:
        rows = [m[1:] for m in SOUND_MUSCLES]
        rows += [rows[GLU], rows[HFL], rows[HAM]]
        self.f_max = [row[0] * k for row, k in zip(rows, f_max_scale, strict=True)]
        self.l_opt = [row[1] for row in rows]
        self.v_max = [row[2] for row in rows]
        self.l_slack = [row[3] for row in rows]
        self.dt = dt
        # Per unit: (index, l_opt, the CE's length change per step at v = 1 [m], l_slack).
        v_steps = [v * lo * dt for v, lo in zip(self.v_max, self.l_opt, strict=True)]
        self._units = list(zip(range(10), self.l_opt, v_steps, self.l_slack, strict=True))
        # Per link: (muscle, joint, sign * r0, phi_max or None, the length change per unit of
        # sin(phi - phi_max) or of phi, and its value at phi_ref).
        self._links = []
        for muscle, joint, sign, r0, phi_max, phi_ref, rho in LINKS:
            ref = math.radians(phi_ref)
            if phi_max is None:
                self._links.append((muscle, joint, sign * r0, None, -sign * rho * r0, ref))
            else:
                top = math.radians(phi_max)
                self._links.append((muscle, joint, sign * r0, top, -sign * rho * r0, math.sin(ref - top)))
        self._rest_length = [lo + ls for lo, ls in zip(self.l_opt, self.l_slack, strict=True)]
        self.activation = [PRE_STIMULATION] * 10
        self.l_ce = list(self.l_opt)
        self.force = [0.0] * 10  # [N]
        self.force_norm = [0.0] * 10  # [F_max]

    def geometry(self, phi: list[float]) -> tuple[list[float], list[float]]:
        """MTU lengths [m] of the ten units and each link's moment arm [m] (signed: positive
        towards larger Geyer angle) at Geyer angles ``phi`` (4) [rad]."""
        lengths = list(self._rest_length)
        arms = []
        for muscle, joint, arm, top, dl, ref in self._links:
            angle = phi[joint]
            if top is None:
                arms.append(arm)
                lengths[muscle] += dl * (angle - ref)
            else:
                arms.append(arm * math.cos(angle - top))
                lengths[muscle] += dl * (math.sin(angle - top) - ref)
        return lengths, arms

    def reset(self, phi: list[float], settle_steps: int = 200) -> None:
        """Start at pre-activation, held ``settle_steps`` steps at ``phi`` so that each CE
        stands where its tendon balances it (from a CE that leaves the tendon at slack)."""
        lengths, _ = self.geometry(phi)
        self.activation = [PRE_STIMULATION] * 10
        self.l_ce = [min(max(length - ls, 0.5 * lo), 1.5 * lo)
                     for length, ls, lo in zip(lengths, self.l_slack, self.l_opt, strict=True)]
        self.force = [0.0] * 10
        self.force_norm = [0.0] * 10
        rest = [PRE_STIMULATION] * 10
        for _ in range(settle_steps):
            self.step(phi, rest)

    def step(self, phi: list[float], stimulation: list[float]) -> list[float]:
        """Advance one step at Geyer angles ``phi`` (4) [rad]; the joint torques (4) [Nm],
        positive towards larger Geyer angle (plantarflexion, extension).

        The torques are those of this step's tendon forces (:attr:`force`); then activation
        and CE length advance by ``dt``. The arithmetic is :func:`tendon_force`,
        :func:`force_length` and :func:`inverse_force_velocity` written out (a call each
        would cost a tenth of the step).
        """
        lengths, arms = self.geometry(phi)
        l_ce, activation, force_norm = self.l_ce, self.activation, self.force_norm
        rate = self.dt / ACTIVATION_TIME_S
        # Module constants as locals: a global look-up costs as much as an addition.
        ref_strain, width_l, half_width, fl_c = TENDON_REF_STRAIN, FL_WIDTH, 0.5 * FL_WIDTH, FL_C
        shape, top, n_ecc, slope = FV_SHAPE, _FV_TOP, FV_ECCENTRIC, _FV_ECCENTRIC_SLOPE
        pre, exp = PRE_STIMULATION, math.exp
        for i, l_opt, v_step, l_slack in self._units:
            lce = l_ce[i]
            strain = (lengths[i] - lce) / l_slack - 1.0
            if strain > 0.0:
                strain /= ref_strain
                f_se = strain * strain
            else:
                f_se = 0.0
            force_norm[i] = f_se
            x = lce / l_opt - 1.0
            width = abs(x) / width_l
            f_l = exp(fl_c * width * width * width)
            if x > 0.0:
                parallel = x / width_l
                parallel *= parallel
            else:
                parallel = 0.0
            b = x + width_l
            if b < 0.0:
                buffer = b / half_width
                buffer *= buffer
            else:
                buffer = 0.0
            a = activation[i]
            # Song and Geyer's arrangement: f_v = (F_SE + F_BE) / (F_PE + A f_l), in F_max.
            f_v = (f_se + buffer) / (parallel + (a if a > pre else pre) * f_l)
            if f_v < 1.0:
                f = f_v if f_v > 0.0 else 0.0
                v = (f - 1.0) / (1.0 + shape * f)
            else:
                g = ((f_v if f_v < top else top) - n_ecc) / (n_ecc - 1.0)
                v = (1.0 + g) / (1.0 - slope * g)
                if v > 1.0:
                    v = 1.0
            l_ce[i] = lce + v * v_step
            s = stimulation[i]
            s = pre if s < pre else (1.0 if s > 1.0 else s)
            activation[i] = a + rate * (s - a)
        f_max = self.f_max
        self.force = force = [fn * fm for fn, fm in zip(force_norm, f_max, strict=True)]
        torque = [0.0, 0.0, 0.0, 0.0]
        for (muscle, joint, *_), arm in zip(self._links, arms, strict=True):
            torque[joint] += arm * force[muscle]
        return torque


@dataclass(frozen=True, slots=True)
class ReflexGains:
    """The reflex circuit's parameters (Geyer and Herr 2010; SCONE-GH's initial values).

    Force gains are per F_max of the muscle read, length offsets in l_opt, the trunk's
    gains per rad and per rad/s, stimulations dimensionless.
    """

    # Stance.
    sol_force: float = 1.2
    gas_force: float = 1.1
    vas_force: float = 1.15
    vas_pre: float = 0.09
    vas_knee_off: float = 0.175  # VAS force feedback only while the knee is flexed beyond this [rad]
    vas_double_support: float = 1.2  # trailing-leg VAS inhibition per body weight the other leg carries
    ta_length: float = 1.1
    ta_length_off: float = 0.71
    sol_ta: float = 0.3
    trunk_kp: float = 1.91
    trunk_kd: float = 0.25
    lean_ref: float = 0.105  # trunk lean reference [rad], 6 deg forward
    hip_pre: float = 0.05  # stance pre-stimulation of HAM, GLU, HFL
    swing_init: float = 0.25  # trailing leg in double support: HFL +, GLU -
    # Swing.
    hfl_length: float = 0.35
    hfl_length_off: float = 0.60
    hfl_lean: float = 1.15  # per rad of trunk lean (from lean_ref) at take-off
    ham_hfl: float = 4.0
    ham_hfl_off: float = 0.85
    ham_force: float = 0.65
    glu_force: float = 0.4
    # Contact (vertical foot force with hysteresis) [N].
    contact_on_n: float = 50.0
    contact_off_n: float = 20.0
    min_flight_s: float = 0.05  # a foot off the ground for less than this has bounced, not stepped [s]


# Gains that walk some cases: a CMA-ES search on physiology and survival only, started from the
# defaults with trunk_kp 4, trunk_kd 0.5 and swing_init 0.5 (a hand change that walked AB1 on
# level ground 5 s instead of 2.2 s), found on 2026-12-20 by
#   benchmarks/fit_reflex_person.py --out fit4.json --start hand.json --sigma 0.7  (run twice:
#   stopped at generation 34, resumed from its checkpoint)
# (its default cases, 10 s; generation 68, cost 0.413 against 2.078 at the start), as the search
# left them (rounded to 4 decimals they walk the same three cases 30 s; an earlier best of the
# same search, rounded so, fell at 0.5 s instead of walking 30 s). 120 s on AB1 and TF1 on
# level ground and AB2 on the treadmill; the other cases
# fall within 2-12 s (benchmarks/plant_physiology.py --persons reflex --reflex-gains searched;
# README). It is not Geyer and Herr's circuit at physiological gains any more: the search drove
# SOL's force gain to 18.7 (literature 1.2), the swing HFL's lean gain to 26 (1.15), the swing
# initiation to 1.9 (0.25) and VAS's double-support inhibition to 29 (1.2), so those
# stimulations saturate at 0 or 1 and act as switches; nor a person's gait (the sound foot
# lands at 4.5-5.2 BW, the prosthetic toe scuffs, the trunk leans up to 32-41 deg). Each of
# the twenty changed by -1 % or +1 %, one at a time: TF1 still walked 10 s on level ground in
# 40 of 40 walks (seed 0).
SEARCHED_GAINS = ReflexGains(
    sol_force=18.661426677191404, gas_force=4.628396496470463, vas_force=0.7688314599171873,
    vas_pre=0.9536609227129613, vas_double_support=29.214578393623906, ta_length=4.227015338780269,
    ta_length_off=0.5869948840188216, sol_ta=0.8840285219457225, trunk_kp=8.868182848373802,
    trunk_kd=0.9208297287715947, lean_ref=0.2834594701372812, hip_pre=0.1509637378985719,
    swing_init=1.9287751911013538, hfl_length=2.3220116967730817, hfl_length_off=0.7748291523350546,
    hfl_lean=25.875899434314437, ham_hfl=0.711030345240989, ham_hfl_off=1.1449357537976361,
    ham_force=0.506110261537339, glu_force=0.06426006688722113,
)


class ReflexPerson:
    """The person's neuromuscular controller: joint torques from muscles, once per step.

    Parameters
    ----------
    mass_kg : float
        Body mass [kg] (for body weight, which scales the load signals).
    residual_length_fraction : float
        Residual thigh length / sound thigh length; scales the residual hip's F_max.
    gains : ReflexGains
    dt : float
        Step [s]; the delays are whole steps of it.
    """

    SOUND, PROSTHETIC = 0, 1

    def __init__(self, mass_kg: float, residual_length_fraction: float,
                 gains: ReflexGains = ReflexGains(), dt: float = 0.001) -> None:
        self.gains = gains
        self.dt = dt
        self.body_weight = mass_kg * 9.81
        scale = [1.0] * 7 + [residual_length_fraction] * 3  # GLU_R, HFL_R, HAM_R
        self.muscles = MuscleSet(scale, dt)
        self._hip_delay, self._knee_delay, self._ankle_delay = (
            round(d / dt) for d in (HIP_DELAY_S, KNEE_DELAY_S, ANKLE_DELAY_S))
        # Sensed each step, read delayed: forces [F_max] (10), CE lengths [l_opt] (10), trunk
        # lean and rate, sound knee flexion, both feet's loads [BW].
        self._senses = DelayLine(self._ankle_delay)
        self._inverse_l_opt = [1.0 / lo for lo in self.muscles.l_opt]
        self.reset()

    def reset(self, phi: list[float] | None = None) -> None:
        """Both feet down, the prosthetic leg leading (it has just landed)."""
        if phi is not None:
            self.muscles.reset(phi)
        self.contact = [True, True]
        self.stance_since = [-1.0, 0.0]  # the prosthetic foot landed last
        self.off_since = [-1.0, -1.0]
        self.takeoff_lean = [self.gains.lean_ref] * 2
        self.t = 0.0
        self.stimulation = [PRE_STIMULATION] * 10

    @staticmethod
    def geyer_angles(lean: float, thighs: tuple[float, float], sound_knee: float,
                     sound_ankle: float) -> list[float]:
        """Geyer's joint angles [rad] (sound ankle, sound knee, sound hip, residual hip)."""
        return [0.5 * math.pi - sound_ankle, math.pi - sound_knee,
                math.pi - (thighs[0] + lean), math.pi - (thighs[1] + lean)]

    def torques(self, lean: float, lean_rate: float, thighs: tuple[float, float], sound_knee: float,
                sound_knee_rate: float, sound_ankle: float, grf_sound: float,
                grf_prosthetic: float) -> tuple[float, float, float, float]:
        """Torques [Nm] of the sound hip, the residual hip (flexion positive), the sound knee
        (flexion positive) and the sound ankle (dorsiflexion positive) for this step.

        ``thighs``: (sound, residual) thigh angles from the vertical [rad]; the feet's vertical
        ground forces [N] switch stance and swing.
        """
        g, m = self.gains, self.muscles
        self.t += self.dt
        loads = (grf_sound, grf_prosthetic)
        for leg in (0, 1):
            on = loads[leg] > (g.contact_off_n if self.contact[leg] else g.contact_on_n)
            if on and not self.contact[leg]:
                # A shorter flight is a bounce; so are the feet's first touches at the start.
                if self.t - self.off_since[leg] >= g.min_flight_s and self.t > START_SETTLE_S:
                    self.stance_since[leg] = self.t
            elif self.contact[leg] and not on:
                self.off_since[leg] = self.t
                self.takeoff_lean[leg] = lean
            self.contact[leg] = on
        phi = self.geyer_angles(lean, thighs, sound_knee, sound_ankle)
        bw = self.body_weight
        # Indices: forces [F_max] 0-9, CE lengths [l_opt] 10-19, trunk lean and rate 20-21,
        # sound knee flexion 22, the feet's loads [BW] 23 (sound) and 24 (prosthetic).
        senses = m.force_norm + [lce * k for lce, k in zip(m.l_ce, self._inverse_l_opt, strict=True)]
        senses += (lean, lean_rate, sound_knee, grf_sound / bw, grf_prosthetic / bw)
        self._senses.push(senses)
        read = self._senses.read
        hip_s, knee_s, ankle_s = read(self._hip_delay), read(self._knee_delay), read(self._ankle_delay)
        self.stimulation = s = [PRE_STIMULATION] * 10
        contact, since = self.contact, self.stance_since
        both = contact[0] and contact[1]
        trailing = (both and since[0] < since[1], both and since[1] < since[0])
        # Sound leg: ankle and knee muscles. (Conditionals rather than max(): a builtin call
        # costs as much as the arithmetic around it.)
        f_sol, f_gas, l_ta = ankle_s[SOL], ankle_s[GAS], ankle_s[10 + TA] - g.ta_length_off
        if l_ta > 0.0:
            s[TA] += g.ta_length * l_ta
        if contact[0]:
            s[SOL] += g.sol_force * f_sol
            s[GAS] += g.gas_force * f_gas
            s[TA] -= g.sol_ta * f_sol
            s[VAS] = g.vas_pre
            if knee_s[22] > g.vas_knee_off:
                s[VAS] += g.vas_force * knee_s[VAS]
            if trailing[0]:
                s[VAS] -= g.vas_double_support * knee_s[24]
        # Hips: (GLU, HFL, HAM) of each side, and the delayed signals they read.
        trunk = g.trunk_kp * (hip_s[20] - g.lean_ref) + g.trunk_kd * hip_s[21]
        for leg, (glu, hfl, ham) in enumerate(((GLU, HFL, HAM), (GLU_R, HFL_R, HAM_R))):
            if contact[leg]:
                share = hip_s[23 + leg]
                if share > 1.0:
                    share = 1.0
                extend, flex = (trunk * share, 0.0) if trunk > 0.0 else (0.0, -trunk * share)
                s[glu] = g.hip_pre + extend
                s[ham] = g.hip_pre + extend
                s[hfl] = g.hip_pre + flex
                if trailing[leg]:
                    s[hfl] += g.swing_init
                    s[glu] -= g.swing_init
            else:
                hfl_stretch = hip_s[10 + hfl] - g.hfl_length_off
                ham_stretch = hip_s[10 + ham] - g.ham_hfl_off
                s[hfl] += (g.hfl_lean * (self.takeoff_lean[leg] - g.lean_ref)
                           + (g.hfl_length * hfl_stretch if hfl_stretch > 0.0 else 0.0)
                           - (g.ham_hfl * ham_stretch if ham_stretch > 0.0 else 0.0))
                s[ham] += g.ham_force * hip_s[ham]
                s[glu] += g.glu_force * hip_s[glu]
        tau = m.step(phi, s)
        knee = -tau[KNEE]
        if sound_knee < 0.0:
            # The knee's passive extension stop, as the reactive person's.
            knee -= KNEE_STOP_NM_PER_RAD * sound_knee + KNEE_STOP_NMS_PER_RAD * min(sound_knee_rate, 0.0)
        return -tau[HIP], -tau[HIP_R], knee, -tau[ANKLE]
