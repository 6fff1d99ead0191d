"""The thesis's imitation reward (seed 001, Eq. 1 and Section III.B.1), for the planar model.

    reward = w_p * exp(-8 * RMSE_pose) + w_i * r_imitation
    r_imitation = 0.75 * exp(-2 * RMSE_angles) + 0.25 * exp(-0.1 * RMSE_velocities)
    r_imitation *= 1.2  if every leg joint angle is within +-25 deg of the reference

with w_p = 0.4, w_i = 0.6. Planar adaptation of the terms the thesis lists:

* pose: pelvis position x, z [m] (the thesis's x, y, z);
* angles: trunk pitch and the six leg joint angles [rad] (the thesis's pelvis list,
  tilt, rotation and hip flexion/adduction, knee, ankle of both legs);
* velocities: the six leg joint rates [rad/s];
* bonus: the six leg joint angles (hips, knees, ankles), all of them inside the band.

Angles in radians, as in the thesis ("all angles ... converted from degrees to radians").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

W_POSE, W_IMITATION = 0.4, 0.6
BONUS_BAND_RAD = math.radians(25.0)
BONUS_FACTOR = 1.2


@dataclass(frozen=True, slots=True)
class RewardTerms:
    """One step's reward and its parts (RMSE in m, rad and rad/s)."""

    reward: float
    pose_rmse: float
    angle_rmse: float
    velocity_rmse: float
    bonus: bool


def _rmse(error: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(error))))


def imitation_reward(pelvis: np.ndarray, pelvis_ref: np.ndarray,
                     angles: np.ndarray, angles_ref: np.ndarray,
                     velocities: np.ndarray, velocities_ref: np.ndarray,
                     bonus_angles: np.ndarray, bonus_angles_ref: np.ndarray) -> RewardTerms:
    """The thesis's reward for one step.

    Parameters
    ----------
    pelvis, pelvis_ref : numpy.ndarray, shape (2,)
        Pelvis position x, z and its reference [m].
    angles, angles_ref : numpy.ndarray, shape (n,)
        Angles that enter the angle RMSE [rad].
    velocities, velocities_ref : numpy.ndarray, shape (m,)
        Joint rates that enter the velocity RMSE [rad/s].
    bonus_angles, bonus_angles_ref : numpy.ndarray, shape (k,)
        Joint angles that must all lie within +-25 deg of the reference for the +20 % bonus [rad].
    """
    pose = _rmse(pelvis - pelvis_ref)
    angle = _rmse(angles - angles_ref)
    velocity = _rmse(velocities - velocities_ref)
    imitation = 0.75 * math.exp(-2.0 * angle) + 0.25 * math.exp(-0.1 * velocity)
    bonus = bool(np.all(np.abs(bonus_angles - bonus_angles_ref) <= BONUS_BAND_RAD))
    if bonus:
        imitation *= BONUS_FACTOR
    reward = W_POSE * math.exp(-8.0 * pose) + W_IMITATION * imitation
    return RewardTerms(reward, pose, angle, velocity, bonus)
