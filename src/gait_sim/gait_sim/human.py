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

The reference is tabulated at :data:`TABLE_SIZE` points so that the 1 kHz loop
evaluates it with two look-ups and a linear interpolation, not a Fourier sum.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import fsolve

from gait_sim.reference_gait import reference_gait
from gait_sim.subject import Anthropometry, Subject, gait_timing

TABLE_SIZE = 2000
PRE_SWING_GAIN = 0.3
SWING_CLEARANCE_END = 0.90  # gait fraction at which a swing foot can touch the ground again


@dataclass(frozen=True, slots=True)
class JointTargets:
    """Reference (angle [rad], velocity [rad/s]) of each joint the person drives."""

    hip_prosthetic: tuple[float, float]
    hip_sound: tuple[float, float]
    knee_sound: tuple[float, float]
    ankle_sound: tuple[float, float]


class _Table:
    """A periodic function of the clip phase, tabulated with its derivative."""

    def __init__(self, series) -> None:
        grid = np.arange(TABLE_SIZE + 1) / TABLE_SIZE
        self.value = series.value(grid).tolist()
        self.rate = series.derivative(grid).tolist()

    def at(self, c: float) -> tuple[float, float]:
        x = c * TABLE_SIZE
        i = int(x)
        f = x - i
        v, r = self.value, self.rate
        return v[i] + f * (v[i + 1] - v[i]), r[i] + f * (r[i + 1] - r[i])


class _Difference:
    """The difference of two Fourier series, with the same value/derivative interface."""

    def __init__(self, a, b) -> None:
        self._a, self._b = a, b

    def value(self, s):
        return self._a.value(s) - self._b.value(s)

    def derivative(self, s):
        return self._a.derivative(s) - self._b.derivative(s)


def _swing_weight(c: float, toe_off: float, before: float = 0.05, back: float = 0.05) -> float:
    """0 in early stance, 1 from toe-off, cosine ramps from ``toe_off - before`` to toe-off
    and back to 0 over the last ``back`` of the cycle, ahead of heel strike."""
    if c < toe_off - before:
        return 0.0
    if c < toe_off:
        return 0.5 - 0.5 * math.cos(math.pi * (c - toe_off + before) / before)
    if c > 1.0 - back:
        return 0.5 + 0.5 * math.cos(math.pi * (c - 1.0 + back) / back)
    return 1.0


class HumanModel:
    """Gait clock with stride-to-stride variability, and the reference joint targets.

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
        self._thigh, self._shank, self._foot = _Table(ref.thigh), _Table(ref.shank), _Table(ref.foot)
        self._swing_ankle = _Table(_Difference(ref.foot, ref.shank))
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

        def legs(a: float, lean: float, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            """Hip to ankle forward, hip to the lowest point of the sole down [m], at clip phases ``c``."""
            thigh = mean + a * (ref.thigh.value(c) - mean) + lean
            shank = mean + a * (ref.shank.value(c) - mean) + lean
            foot = a * ref.foot.value(c)  # sole angle, toe up positive
            heel = body.ankle_height * np.cos(foot) + body.heel_offset * np.sin(foot)
            sole = np.maximum(heel, heel - body.foot_length * np.sin(foot))
            return (thigh_length * np.sin(thigh) + shank_length * np.sin(shank),
                    thigh_length * np.cos(thigh) + shank_length * np.cos(shank) + sole)

        def mismatch(x: np.ndarray) -> list[float]:
            a, lean = x
            forward, _ = legs(a, lean, flat)
            _, down = legs(a, lean, strike)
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

    def pre_swing_relaxation(self, s: float, floor: float = PRE_SWING_GAIN) -> float:
        """Gain factor of a leg's PD at gait fraction ``s``: dips to ``floor`` around
        toe-off, 1 elsewhere (the sound knee and ankle use :data:`PRE_SWING_GAIN`; the
        prosthetic-side hip its own, see :mod:`gait_sim.plant`)."""
        start, end = self.stance_fraction - 0.12, self.stance_fraction + 0.04
        if start < s < end:
            bump = math.sin(math.pi * (s - start) / (end - start))
            return 1.0 - (1.0 - floor) * bump
        return 1.0

    def in_swing_clearance_window(self, s: float) -> bool:
        """True in swing of a leg at gait fraction ``s``: from its toe-off to 90 % of the cycle."""
        return self.stance_fraction < s < SWING_CLEARANCE_END

    def _clip_phase(self, s: float) -> tuple[float, float]:
        """The clip's phase for gait fraction ``s``, and its rate d(clip phase)/ds."""
        toe_off, stance = self._toe_off, self.stance_fraction
        if s < stance:
            rate = toe_off / stance
            return s * rate, rate
        rate = (1.0 - toe_off) / (1.0 - stance)
        return toe_off + (s - stance) * rate, rate

    def _leg(self, s: float) -> tuple[tuple[float, float], ...]:
        c, rate = self._clip_phase(s % 1.0)
        per_second = rate / self.stride_time
        a = self.excursion_scale
        thigh, thigh_rate = self._thigh.at(c)
        shank, shank_rate = self._shank.at(c)
        foot, foot_rate = self._foot.at(c)
        thigh = self._thigh_mean + a * (thigh - self._thigh_mean) + self.lean
        shank = self._thigh_mean + a * (shank - self._thigh_mean) + self.lean
        foot *= a
        k = a * per_second
        thigh_rate, shank_rate, foot_rate = thigh_rate * k, shank_rate * k, foot_rate * k
        ankle, ankle_rate = foot - shank, foot_rate - shank_rate
        w = _swing_weight(c, self._toe_off)
        if w > 0.0:
            swing, swing_rate = self._swing_ankle.at(c)
            ankle += w * (swing - ankle)
            ankle_rate += w * (swing_rate * per_second - ankle_rate)
        return ((thigh, thigh_rate), (thigh - shank, thigh_rate - shank_rate),
                (ankle, ankle_rate))

    def targets(self) -> JointTargets:
        hip_p = self._leg(self.s)[0]
        hip_s, knee_s, ankle_s = self._leg(self.s + 0.5)
        return JointTargets(hip_p, hip_s, knee_s, ankle_s)
