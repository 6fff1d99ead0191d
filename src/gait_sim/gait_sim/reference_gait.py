"""Sagittal joint trajectories of one real walking stride, as smooth periodic functions.

Source: the motion-capture walk that the pybullet wheel ships as a DeepMimic clip,
``pybullet_data/data/motions/humanoid3d_walk.txt`` (one stride, 39 frames over
1.27 s, 0.98 m/s, root height 0.85 m). Conversion:

1. The root, right hip, knee and ankle rotations are chained (quaternions in
   DeepMimic order w, x, y, z; y up, x forward, z lateral) to give each segment's
   absolute sagittal angle: the angle in the x-y plane of the rotated thigh and
   shank axes (0, -1, 0) from the downward vertical, positive forward, and of the
   rotated foot axis (1, 0, 0) from the horizontal, positive toe-up. Absolute
   angles are what a model with an upright trunk needs (the clip's pelvis is
   pitched by about 5 deg).
2. Heel strike is the knee's minimum at the end of swing (frame 36); the
   stride is rotated to start there. Toe-off is where the knee passes 40 deg
   of flexion while flexing (0.61 of the stride, Winter's 61 %).
3. Each angle is fitted with a 6-harmonic Fourier series in the gait-cycle
   fraction, which gives smooth positions and velocities.

Units: radians and the gait-cycle fraction ``s`` in [0, 1). Hip flexion,
knee flexion and ankle dorsiflexion are positive.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np
import pybullet_data

CLIP = Path(pybullet_data.getDataPath()) / "data" / "motions" / "humanoid3d_walk.txt"
CLIP_SPEED_M_S = 0.98  # 1.24 m of root travel in 1.27 s
CLIP_LEG_LENGTH_M = 0.85  # root (pelvis) height of the clip's humanoid
HEEL_STRIKE_FRAME = 36
HARMONICS = 6

# Column offsets of the right leg in a humanoid3d frame (after the frame duration).
_ROOT, _RIGHT_HIP, _RIGHT_KNEE, _RIGHT_ANKLE = slice(4, 8), slice(16, 20), 20, slice(21, 25)


def _rotate(quat_wxyz: np.ndarray, vector: np.ndarray) -> np.ndarray:
    """Rotate ``vector`` by each unit quaternion (w, x, y, z); shapes (N, 4), (3,) -> (N, 3)."""
    w, xyz = quat_wxyz[:, :1], quat_wxyz[:, 1:]
    t = 2.0 * np.cross(xyz, vector)
    return vector + w * t + np.cross(xyz, t)


def _rotate_rows(quat_wxyz: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """Rotate row i of ``vectors`` by quaternion i; shapes (N, 4), (N, 3) -> (N, 3)."""
    w, xyz = quat_wxyz[:, :1], quat_wxyz[:, 1:]
    t = 2.0 * np.cross(xyz, vectors)
    return vectors + w * t + np.cross(xyz, t)


def _about_z(angle: np.ndarray) -> np.ndarray:
    """Quaternions (w, x, y, z) of rotations by ``angle`` [rad] about z; shape (N,) -> (N, 4)."""
    half = angle / 2
    zeros = np.zeros_like(half)
    return np.stack([np.cos(half), zeros, zeros, np.sin(half)], axis=1)


@dataclass(frozen=True)
class FourierSeries:
    """f(s) = a0 + sum_k a_k cos(2 pi k s) + b_k sin(2 pi k s), s the gait-cycle fraction."""

    a0: float
    a: np.ndarray
    b: np.ndarray

    @classmethod
    def fit(cls, s: np.ndarray, values: np.ndarray, harmonics: int = HARMONICS) -> FourierSeries:
        k = np.arange(1, harmonics + 1)
        basis = np.hstack(
            [np.ones((s.size, 1)), np.cos(2 * np.pi * np.outer(s, k)), np.sin(2 * np.pi * np.outer(s, k))]
        )
        coef, *_ = np.linalg.lstsq(basis, values, rcond=None)
        return cls(float(coef[0]), coef[1 : harmonics + 1], coef[harmonics + 1 :])

    def value(self, s: float | np.ndarray) -> float | np.ndarray:
        k = np.arange(1, self.a.size + 1)
        arg = 2 * np.pi * np.multiply.outer(s, k)
        return self.a0 + np.cos(arg) @ self.a + np.sin(arg) @ self.b

    def derivative(self, s: float | np.ndarray) -> float | np.ndarray:
        """df/ds (per gait cycle); divide by the stride time for a rate per second."""
        k = np.arange(1, self.a.size + 1)
        arg = 2 * np.pi * np.multiply.outer(s, k)
        return (np.cos(arg) @ (self.b * 2 * np.pi * k)) - (np.sin(arg) @ (self.a * 2 * np.pi * k))


@dataclass(frozen=True)
class ReferenceGait:
    """Absolute segment angles of one leg against gait-cycle fraction (heel strike at 0).

    Joint angles follow: hip = thigh, knee = thigh - shank, ankle = foot - shank
    (for an upright trunk).
    """

    thigh: FourierSeries
    shank: FourierSeries
    foot: FourierSeries
    toe_off: float  # gait-cycle fraction of toe-off in the clip


@cache
def reference_gait() -> ReferenceGait:
    """The clip's right-leg trajectories, converted as described in the module docstring."""
    frames = np.array(json.loads(CLIP.read_text())["Frames"])
    frames = np.roll(frames, -HEEL_STRIKE_FRAME, axis=0)
    duration = frames[:, 0]
    s = np.concatenate([[0.0], np.cumsum(duration[:-1])]) / duration.sum()

    down, forward = np.array([0.0, -1.0, 0.0]), np.array([1.0, 0.0, 0.0])
    root, hip, ankle = frames[:, _ROOT], frames[:, _RIGHT_HIP], frames[:, _RIGHT_ANKLE]
    knee = -frames[:, _RIGHT_KNEE]  # the clip's knee is 1-DoF about z, flexion negative

    def chain(*rotations: np.ndarray, vector: np.ndarray) -> np.ndarray:
        for quat in reversed(rotations):
            vector = _rotate(quat, vector) if vector.ndim == 1 else _rotate_rows(quat, vector)
        return vector

    thigh_axis = chain(root, hip, vector=down)
    thigh = np.arctan2(thigh_axis[:, 0], -thigh_axis[:, 1])
    shank = thigh - knee
    foot_axis = chain(root, hip, _about_z(-knee), ankle, vector=forward)
    foot = np.arctan2(foot_axis[:, 1], foot_axis[:, 0])

    flexing = np.gradient(knee) > 0
    crossing = np.nonzero(flexing[1:] & (knee[:-1] < np.radians(40)) & (knee[1:] >= np.radians(40)))[0]
    i = int(crossing[0])
    toe_off = s[i] + (s[i + 1] - s[i]) * (np.radians(40) - knee[i]) / (knee[i + 1] - knee[i])
    return ReferenceGait(
        FourierSeries.fit(s, thigh),
        FourierSeries.fit(s, shank),
        FourierSeries.fit(s, foot),
        float(toe_off),
    )
