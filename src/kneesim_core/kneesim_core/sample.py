"""What the plant reports each step: device sensors, and ground truth for evaluation only.

Both are named tuples, not dataclasses: the plant makes one of each per 1 ms step,
and a frozen dataclass took 3-5 times as long to construct.
"""

from __future__ import annotations

from typing import NamedTuple


class SensorSample(NamedTuple):
    """One sample of the prosthesis's own sensors (what a real device measures).

    Attributes
    ----------
    t : float
        Simulation time [s].
    knee_angle : float
        Prosthetic knee flexion [rad], 0 at full extension, positive in flexion
        (potentiometer: noise and quantisation applied).
    knee_velocity : float
        Knee flexion velocity [rad/s] (differentiated, filtered encoder signal).
    pylon_load : float
        Axial pylon load [N], compression positive (load cell, with noise).
    knee_torque : float
        Knee torque actually applied by the motor [Nm], flexion positive.
    """

    t: float
    knee_angle: float
    knee_velocity: float
    pylon_load: float
    knee_torque: float


class GroundTruth(NamedTuple):
    """Evaluation-only truth from the simulator; a controller must not use it.

    Attributes
    ----------
    t : float
        Simulation time [s].
    stance : bool
        True while the prosthetic foot carries load (contact force above a small threshold).
    heel_strike : bool
        True on the one step where prosthetic-foot contact begins.
    toe_off : bool
        True on the one step where prosthetic-foot contact ends.
    knee_angle : float
        Noise-free knee flexion [rad].
    knee_velocity : float
        Noise-free knee flexion velocity [rad/s].
    vertical_grf : float
        Vertical ground reaction force under the prosthetic foot [N].
    sound_vertical_grf : float
        Vertical ground reaction force under the sound foot [N].
    pelvis_height : float
        Pelvis (hip-joint) height above the ground [m].
    fallen : bool
        True once the pelvis has dropped below the fall threshold.
    """

    t: float
    stance: bool
    heel_strike: bool
    toe_off: bool
    knee_angle: float
    knee_velocity: float
    vertical_grf: float
    sound_vertical_grf: float
    pelvis_height: float
    fallen: bool
