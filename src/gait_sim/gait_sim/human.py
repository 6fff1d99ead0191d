"""The human side of the plant: a gait clock and PD tracking of a reference stride.

The person drives both hips and the sound knee and ankle towards the reference
stride of :mod:`gait_sim.reference_gait`, re-timed and re-scaled for the task:

* stride time and stance fraction follow the walking speed
  (:func:`gait_sim.subject.gait_timing`); each stride draws its time and its
  excursion from the subject's coefficients of variation;
* the absolute thigh and shank angles are scaled about the thigh's mean angle,
  and the foot angle about level, by one excursion factor, and both segments
  lean by one angle, the two chosen so that, with this subject's segment lengths,
  (1) the ankle of the flat stance foot travels (relative to the hip) exactly as
  far as the body progresses while the foot is flat, and (2) at heel strike the
  leading leg's sole is level with the trailing leg's, pressed ``sole_sink_m``
  into the ground: the legs'
  kinematics then agree with the walking speed instead of fighting it, and the
  swinging foot reaches the ground when the stride says it lands. (Without the
  lean, the shrunken strides of slow walking kept the stance leg tilted forward:
  at 0.6 m/s the hip stayed high through late stance and the other foot landed
  12 % of a cycle late, then bounced.) One pivot for thigh and shank scales the
  knee angle about full extension (slow walkers flex less, and the leg is still
  straight at heel strike); scaling segment angles, not joint angles, keeps the
  stance foot flat on the ground. Joint angles follow for an upright trunk:
  hip = thigh, knee = thigh - shank, ankle = foot - shank;
* from terminal stance through swing the ankle follows the clip's own ankle
  angle: its push-off plantarflexion unloads the trailing leg, and its near-neutral
  swing ankle gives toe clearance. It is blended smoothly from the flat-foot
  ankle between mid-stance and toe-off, and back before heel strike;
* the stride is warped piecewise-linearly so that the clip's toe-off lands at the
  task's stance fraction.

The gait clock ``s`` in [0, 1) is the prosthetic leg's gait-cycle fraction
(heel strike at 0); the sound leg runs half a cycle ahead. The prosthetic knee
and ankle are not driven by the person.

Each stride tabulates what the person does with a leg (:class:`LegDrive`: the
reference above, and the pre-swing gains and pull-off below) against gait
fraction at :data:`TABLE_SIZE` points, so that the 1 kHz loop reads it with one
look-up and a linear interpolation per leg, not a Fourier sum.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.optimize import fsolve

from gait_sim.reference_gait import reference_gait
from gait_sim.subject import Anthropometry, Subject, gait_timing

TABLE_SIZE = 2000
SWING_CLEARANCE_END = 0.90  # gait fraction at which a swing foot can touch the ground again
# The trailing sound leg relaxes in pre-swing: the PD gain of its knee dips to PRE_SWING_GAIN
# around toe-off, so that the knee folds as it unloads instead of vaulting the body over a
# stiff leg. Its ankle relaxes less (the square root of the knee's factor), so that it still
# pushes off and hands the body over to the prosthetic leg gently: with the ankle's gain at
# the knee's factor squared, the body fell onto the prosthesis and the level-ground loading
# peak rose by 0.02-0.05 BW (benchmarks/load_peak.py).
PRE_SWING_GAIN = 0.3
# Pre-swing of the prosthetic leg, as a transfemoral user walks it. The hip is not a stiff
# position servo there: its PD gain dips to HIP_PRE_SWING_GAIN around toe-off and a hip-flexor
# pull-off torque (Winter's H3 burst) drives the thigh instead. With a stiff hip servo the
# planted foot, the tethered pelvis and the prescribed thigh angle fix the knee angle by
# geometry, so the knee reached ~52 deg before toe-off whatever its torque, and the swing peak
# followed 40 ms later, insensitive to the swing impedance. With this pre-swing the knee
# leaves the ground at ~43 deg near 66 % of the cycle and the swing peak is the swing's own.
PULL_OFF_NM_PER_KG = 0.6
PULL_OFF_START, PULL_OFF_END = 0.45, 0.72
HIP_PRE_SWING_GAIN = 0.3


class LegDrive(NamedTuple):
    """What the person does with one leg at one gait fraction.

    Angles [rad] and rates [rad/s] of the reference the joints are driven to, and
    the gain factors of the pre-swing (1 outside it).
    """

    hip: float
    hip_rate: float
    knee: float
    knee_rate: float
    ankle: float
    ankle_rate: float
    pre_swing_gain: float  # of the sound knee's PD; its ankle's is the square root
    hip_pre_swing_gain: float  # of the prosthetic side's hip PD
    pull_off: float  # the prosthetic hip's pull-off burst, 0 to 1


def _swing_weight(c: np.ndarray, toe_off: float, before: float = 0.05,
                  back: float = 0.05) -> np.ndarray:
    """0 in early stance, 1 from toe-off, cosine ramps from ``toe_off - before`` to toe-off
    and back to 0 over the last ``back`` of the cycle, ahead of heel strike."""
    rising = 0.5 - 0.5 * np.cos(np.pi * (c - toe_off + before) / before)
    falling = 0.5 + 0.5 * np.cos(np.pi * (c - 1.0 + back) / back)
    return np.select([c < toe_off - before, c < toe_off, c > 1.0 - back], [0.0, rising, falling], 1.0)


def _bump(s: np.ndarray, start: float, end: float) -> np.ndarray:
    """A half sine from ``start`` to ``end``, 0 elsewhere."""
    inside = (s > start) & (s < end)
    return np.where(inside, np.sin(np.pi * (s - start) / (end - start)), 0.0)


class HumanModel:
    """Gait clock with stride-to-stride variability, and what the person drives the joints to.

    Each stride tabulates both legs' drive (:class:`LegDrive`) against gait
    fraction at :data:`TABLE_SIZE` points, so that the 1 kHz loop reads it with
    one look-up and a linear interpolation per leg (:meth:`drive`).

    Parameters
    ----------
    subject : Subject
        Supplies cadence and variability.
    anthro : Anthropometry
        The sound leg's segments (thigh, shank, foot), which the stride is fitted to.
    rng : numpy.random.Generator
        Source of the stride-to-stride variability.
    sole_sink_m : float
        How far the loaded trailing sole is pressed into the ground at heel
        strike [m]; the stride is fitted so that the leading foot lands then.
    """

    def __init__(self, subject: Subject, anthro: Anthropometry, rng: np.random.Generator,
                 sole_sink_m: float = 0.0) -> None:
        self._gait = subject.gait
        self._sole_sink = sole_sink_m
        self._anthro = anthro
        self._rng = rng
        ref = reference_gait()
        self._ref = ref
        self._toe_off = ref.toe_off
        # Fractions 0, 1/N, ..., 1 of a cycle: of the clip's for the reference, of the
        # stride's for the drive table.
        self._grid = np.arange(TABLE_SIZE + 1) / TABLE_SIZE
        self._clip = {name: (series.value(self._grid), series.derivative(self._grid))
                      for name, series in (("thigh", ref.thigh), ("shank", ref.shank),
                                           ("foot", ref.foot))}
        self._thigh_mean = ref.thigh.a0
        self._scaling_cache: dict[tuple[float, float, float], tuple[float, float]] = {}
        self.s = 0.0
        self.stride_index = 0
        self.reset(0.0, speed=1.0)

    def expected_stride_time(self, speed: float) -> float:
        """Nominal stride time at ``speed`` [s], before stride-to-stride variability."""
        return gait_timing(speed, self._gait.cadence_scale)[0]

    def reset(self, s: float, speed: float) -> None:
        self.s = s
        self.stride_index = 0
        self._new_stride(speed)

    def _new_stride(self, speed: float) -> None:
        nominal, stance = gait_timing(speed, self._gait.cadence_scale)
        self.speed = speed
        # Normal stride-to-stride variability, clipped at 2 SD: a person's next stride is
        # not a stumble (and 2 SD of the shipped subjects' 2-4 % stays within 10 %).
        z = min(max(self._rng.standard_normal(), -2.0), 2.0)
        self.stride_time = nominal * (1.0 + self._gait.stride_time_cv * z)
        self.stance_fraction = stance
        noise = 1.0 + self._gait.hip_amplitude_cv * self._rng.standard_normal()
        scale, self.lean = self._consistent_scaling(speed, self.stride_time, stance)
        self.excursion_scale = scale * noise
        self._table, self._table_steps = self._tabulate_drive()

    def _consistent_scaling(self, speed: float, stride_time: float, stance: float) -> tuple[float, float]:
        """The excursion factor and the lean [rad] that fit this stride (see the module docstring)."""
        key = (round(speed, 3), round(stride_time, 3), round(stance, 3))
        cached = self._scaling_cache.get(key)
        if cached is not None:
            return cached
        ref, body, mean = self._ref, self._anthro, self._thigh_mean
        thigh_length, shank_length = body.sound_thigh.length, body.sound_shank.length
        # Foot-flat part of the clip's stance: from 10 % to 45 % of its cycle.
        flat = np.array([0.10, 0.45])
        progression = speed * stride_time * (flat[1] - flat[0]) * stance / ref.toe_off
        # Heel strike: the leading leg at clip phase 0, the trailing one at gait fraction 0.5.
        strike = np.array([0.0, 0.5 * ref.toe_off / stance])

        # The clip's segment angles at those phases, evaluated once rather than per solver step.
        clip_angles = {c: (ref.thigh.value(phases), ref.shank.value(phases), ref.foot.value(phases))
                       for c, phases in (("flat", flat), ("strike", strike))}

        def legs(a: float, lean: float, c: str) -> tuple[np.ndarray, np.ndarray]:
            """Hip to ankle forward, hip to the lowest point of the sole down [m], at clip phases ``c``."""
            clip_thigh, clip_shank, clip_foot = clip_angles[c]
            thigh = mean + a * (clip_thigh - mean) + lean
            shank = mean + a * (clip_shank - mean) + lean
            foot = a * clip_foot  # sole angle, toe up positive
            heel = body.ankle_height * np.cos(foot) + body.heel_offset * np.sin(foot)
            sole = np.maximum(heel, heel - body.foot_length * np.sin(foot))
            return (thigh_length * np.sin(thigh) + shank_length * np.sin(shank),
                    thigh_length * np.cos(thigh) + shank_length * np.cos(shank) + sole)

        def mismatch(x: np.ndarray) -> list[float]:
            a, lean = x
            forward, _ = legs(a, lean, "flat")
            _, down = legs(a, lean, "strike")
            return [forward[0] - forward[1] - progression, down[0] - down[1] + self._sole_sink]

        solution, _, converged, message = fsolve(mismatch, [1.0, 0.0], full_output=True)
        if converged != 1:
            raise RuntimeError(f"no consistent stride scaling at {speed} m/s: {message}")
        scaling = (float(solution[0]), float(solution[1]))
        self._scaling_cache[key] = scaling
        return scaling

    def advance(self, dt: float, speed: float) -> bool:
        """Move the clock by ``dt`` [s]; True when a new prosthetic stride begins."""
        self.s += dt / self.stride_time
        if self.s < 1.0:
            return False
        self.s -= 1.0
        self.stride_index += 1
        self._new_stride(speed)
        return True

    def entrain(self, heel_strike_s: float) -> None:
        """Pull the gait clock towards the phase a heel strike should have happened at.

        People entrain their rhythm to foot contact (phase resetting); without it a
        late landing leaves the reference's push-off out of step with the real stance.
        ``heel_strike_s`` is 0 for the prosthetic foot and 0.5 for the sound foot.
        """
        error = (heel_strike_s - self.s + 0.5) % 1.0 - 0.5
        self.s = (self.s + self._gait.phase_reset_gain * error) % 1.0

    def in_swing_clearance_window(self, s: float) -> bool:
        """True in swing of a leg at gait fraction ``s``: from its toe-off to 90 % of the cycle."""
        return self.stance_fraction < s < SWING_CLEARANCE_END

    def drive(self) -> tuple[LegDrive, LegDrive]:
        """What the person does now with the prosthetic leg and with the sound leg."""
        return self._drive_at(self.s), self._drive_at((self.s + 0.5) % 1.0)

    def _drive_at(self, s: float) -> LegDrive:
        x = s * TABLE_SIZE
        i = min(int(x), TABLE_SIZE - 1)  # s can round to 1.0: (-1e-17) % 1.0 == 1.0
        f = x - i
        # Spelt out rather than a comprehension over the nine fields: 1.4 us against 3.3 us
        # a leg, twice every 1 ms step.
        a0, a1, a2, a3, a4, a5, a6, a7, a8 = self._table[i]
        d0, d1, d2, d3, d4, d5, d6, d7, d8 = self._table_steps[i]
        return LegDrive(a0 + f * d0, a1 + f * d1, a2 + f * d2, a3 + f * d3, a4 + f * d4,
                        a5 + f * d5, a6 + f * d6, a7 + f * d7, a8 + f * d8)

    def _tabulate_drive(self) -> tuple[list[list[float]], list[list[float]]]:
        """A leg's :class:`LegDrive` for this stride at gait fractions 0, 1/N, ..., 1, and
        the steps from each row to the next; both legs read it, the sound leg half a cycle on."""
        s = self._grid
        toe_off, stance = self._toe_off, self.stance_fraction
        # The stride is warped piecewise-linearly onto the clip so that the clip's toe-off
        # lands at the task's stance fraction.
        in_stance = s < stance
        c = np.where(in_stance, s * toe_off / stance, toe_off + (s - stance) * (1.0 - toe_off) / (1.0 - stance))
        per_second = np.where(in_stance, toe_off / stance, (1.0 - toe_off) / (1.0 - stance)) / self.stride_time

        def clip(name: str) -> tuple[np.ndarray, np.ndarray]:
            value, rate = self._clip[name]
            return np.interp(c, self._grid, value), np.interp(c, self._grid, rate) * per_second

        (thigh, thigh_rate), (shank, shank_rate), (foot, foot_rate) = clip("thigh"), clip("shank"), clip("foot")
        # From terminal stance through swing the ankle follows the clip's own ankle angle,
        # unscaled; before, the flat foot's.
        swing_ankle, swing_ankle_rate = foot - shank, foot_rate - shank_rate
        a, mean = self.excursion_scale, self._thigh_mean
        thigh, thigh_rate = mean + a * (thigh - mean) + self.lean, a * thigh_rate
        shank, shank_rate = mean + a * (shank - mean) + self.lean, a * shank_rate
        ankle, ankle_rate = a * foot - shank, a * foot_rate - shank_rate
        w = _swing_weight(c, toe_off)
        ankle, ankle_rate = ankle + w * (swing_ankle - ankle), ankle_rate + w * (swing_ankle_rate - ankle_rate)

        pre_swing = _bump(s, stance - 0.12, stance + 0.04)
        columns = (
            thigh, thigh_rate, thigh - shank, thigh_rate - shank_rate, ankle, ankle_rate,
            1.0 - (1.0 - PRE_SWING_GAIN) * pre_swing, 1.0 - (1.0 - HIP_PRE_SWING_GAIN) * pre_swing,
            _bump(s, PULL_OFF_START, PULL_OFF_END),
        )
        table = np.column_stack(columns)
        return table.tolist(), np.diff(table, axis=0).tolist()
