"""The imitation reference: the DeepMimic walking clip as whole-body sagittal targets.

Source: :func:`gait_sim.reference_gait.reference_gait`, the pybullet wheel's
``humanoid3d_walk.txt`` converted to absolute thigh, shank and foot angles of one
leg as 6-harmonic Fourier series of the gait-cycle fraction (the conversion is
documented there). From it, for this subject:

* joint angles (upright trunk): hip = thigh, knee = thigh - shank,
  ankle = foot - shank; the prosthetic leg runs at gait fraction ``s`` (its heel
  strike at 0) and the sound leg half a cycle ahead, as in the plant;
* joint velocities: the series' analytic derivatives divided by the stride time;
* stride time: the clip's own (1.27 s); speed: the clip's 0.98 m/s scaled by the
  leg length over the clip's 0.85 m (geometric similarity at the clip's cadence);
* pelvis height: the hip height at which the lower of the two feet (heel or toe,
  this subject's segment lengths) touches the ground; its rate by differentiating
  the tabulated height;
* pelvis fore-aft position: ``speed * t``; trunk pitch 0 (the conversion removes
  the clip's pelvis tilt).

Units: m, rad, s.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache

import numpy as np
from gait_sim.reference_gait import CLIP, CLIP_LEG_LENGTH_M, CLIP_SPEED_M_S, reference_gait
from gait_sim.subject import Anthropometry

TABLE_SIZE = 2000


@cache
def clip_stride_time() -> float:
    """Duration of the clip's one stride [s] (the sum of its frame durations)."""
    return float(sum(frame[0] for frame in json.loads(CLIP.read_text())["Frames"]))


@dataclass(frozen=True, slots=True)
class ReferenceState:
    """The reference at one instant.

    Attributes
    ----------
    pelvis : numpy.ndarray, shape (2,)
        Pelvis (hip-joint) position x, z [m].
    pelvis_velocity : numpy.ndarray, shape (2,)
        Its rate [m/s].
    pitch, pitch_velocity : float
        Trunk pitch [rad] and rate [rad/s].
    angles, velocities : numpy.ndarray, shape (6,)
        Joint angles [rad] and rates [rad/s] in :data:`drl_agents.body.LEG_JOINTS` order.
    phase : float
        Prosthetic-leg gait-cycle fraction in [0, 1).
    """

    pelvis: np.ndarray
    pelvis_velocity: np.ndarray
    pitch: float
    pitch_velocity: float
    angles: np.ndarray
    velocities: np.ndarray
    phase: float


class ImitationReference:
    """Whole-body reference of the clip for one subject's segment lengths.

    Parameters
    ----------
    anthro : Anthropometry
        Segment lengths of the model (sound shank and the pylon differ).
    """

    def __init__(self, anthro: Anthropometry) -> None:
        self.anthro = anthro
        self.stride_time = clip_stride_time()
        self.speed = CLIP_SPEED_M_S * anthro.leg_length / CLIP_LEG_LENGTH_M
        self._gait = reference_gait()
        # Tabulated (columns: 6 angles, 6 rates, height, height rate) so that one step of
        # the environment costs a look-up and a linear interpolation, not Fourier sums.
        s = np.arange(TABLE_SIZE + 1) / TABLE_SIZE
        prosthetic, sound = self._leg(s), self._leg((s + 0.5) % 1.0)
        height = self._pelvis_height(s)
        height_rate = np.gradient(np.concatenate([height[-2:-1], height, height[1:2]]), 1.0 / TABLE_SIZE)
        self._table = np.column_stack(
            [*sound[:3], *prosthetic[:3], *sound[3:], *prosthetic[3:],
             height, height_rate[1:-1] / self.stride_time]
        )

    def _leg(self, s: np.ndarray) -> tuple[np.ndarray, ...]:
        """Joint angles (hip, knee, ankle) and rates per gait fraction [rad, rad/s]."""
        g = self._gait
        thigh, shank, foot = g.thigh.value(s), g.shank.value(s), g.foot.value(s)
        rate = 1.0 / self.stride_time
        thigh_rate, shank_rate = g.thigh.derivative(s) * rate, g.shank.derivative(s) * rate
        foot_rate = g.foot.derivative(s) * rate
        return (thigh, thigh - shank, foot - shank,
                thigh_rate, thigh_rate - shank_rate, foot_rate - shank_rate)

    def _pelvis_height(self, s: np.ndarray) -> np.ndarray:
        """Hip height with the lower foot on the ground, per prosthetic gait fraction [m]."""
        a, g = self.anthro, self._gait
        depths = []
        for phase, shank_length in ((s, a.pylon.length), ((s + 0.5) % 1.0, a.sound_shank.length)):
            thigh, shank, foot = g.thigh.value(phase), g.shank.value(phase), g.foot.value(phase)
            ankle = a.sound_thigh.length * np.cos(thigh) + shank_length * np.cos(shank)
            heel = ankle + a.ankle_height * np.cos(foot) + a.heel_offset * np.sin(foot)
            toe = heel - a.foot_length * np.sin(foot)
            depths.append(np.maximum(heel, toe))
        return np.maximum(*depths)

    def at(self, t: float, phase0: float = 0.0) -> ReferenceState:
        """The reference ``t`` seconds after an episode that started at gait fraction ``phase0``."""
        s = (phase0 + t / self.stride_time) % 1.0
        x = s * TABLE_SIZE
        i = min(int(x), TABLE_SIZE - 1)
        row = self._table[i] + (x - i) * (self._table[i + 1] - self._table[i])
        return ReferenceState(np.array([self.speed * t, row[12]]), np.array([self.speed, row[13]]),
                              0.0, 0.0, row[:6], row[6:12], float(s))
