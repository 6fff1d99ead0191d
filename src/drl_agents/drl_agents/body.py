"""The deep-RL variant of the plant's planar model: a free trunk pitch and joint ranges.

:func:`gait_sim.model.build_urdf` holds the trunk upright (the plant's harness);
the agents must balance it, so :func:`build_drl_urdf` alters that URDF:

* ``slide_z`` now ends in a massless ``pelvis_carrier`` link, and a new revolute
  joint ``pelvis_pitch`` (about +y, forward lean positive) carries the pelvis and
  trunk (HAT). The hip joints stay relative to the pelvis, so a hip angle is the
  anatomical hip flexion (thigh from the trunk axis).
* The human joints become revolute with anatomical ranges (:data:`JOINT_RANGES_DEG`),
  enforced by Bullet as hard stops, instead of ``continuous``.

Segment masses, lengths and inertias are those of :func:`gait_sim.subject.anthropometry`.
"""

from __future__ import annotations

import math
import re

from gait_sim.model import build_urdf
from gait_sim.subject import Anthropometry

DRL_JOINTS = (
    "slide_x", "slide_z", "pelvis_pitch",
    "hip_sound", "knee_sound", "ankle_sound",
    "hip_prosthetic", "knee_prosthetic", "ankle_prosthetic",
)
# The six leg joints, in the order used by observations, references and rewards.
LEG_JOINTS = DRL_JOINTS[3:]
PITCH_RANGE_DEG = (-90.0, 90.0)
# Anatomical ranges [deg] (hip flexion, knee flexion, ankle dorsiflexion positive).
JOINT_RANGES_DEG = {
    "hip_sound": (-30.0, 120.0),
    "knee_sound": (-5.0, 140.0),
    "ankle_sound": (-45.0, 30.0),
    "hip_prosthetic": (-30.0, 120.0),
    "ankle_prosthetic": (-30.0, 30.0),
}


def _limit(lower_deg: float, upper_deg: float) -> str:
    return (f'<limit lower="{math.radians(lower_deg):.5f}" upper="{math.radians(upper_deg):.5f}" '
            'effort="1000" velocity="50"/>')


def build_drl_urdf(anthro: Anthropometry, knee_flexion_stop_rad: float) -> str:
    """URDF text of the model with a free trunk pitch and limited human joints.

    The joints, in order, are :data:`DRL_JOINTS`.
    """
    urdf = build_urdf(anthro, knee_flexion_stop_rad)
    slide_z = '<joint name="slide_z" type="prismatic"><parent link="cart"/><child link="pelvis"/>'
    assert slide_z in urdf, "gait_sim.model.build_urdf changed its slide_z joint"
    pitch = (
        '<joint name="pelvis_pitch" type="revolute"><parent link="pelvis_carrier"/>'
        '<child link="pelvis"/><origin xyz="0 0 0"/><axis xyz="0 1 0"/>'
        f"{_limit(*PITCH_RANGE_DEG)}</joint>"
    )
    # Joints load in document order, so the pitch joint goes right after slide_z.
    urdf = re.sub(r'(<joint name="slide_z".*?</joint>)', lambda m: m.group(1) + pitch, urdf, count=1)
    urdf = urdf.replace(slide_z, slide_z.replace('<child link="pelvis"/>', '<child link="pelvis_carrier"/>'))
    carrier = ('<link name="pelvis_carrier"><inertial><origin xyz="0 0 0"/><mass value="0.01"/>'
               '<inertia ixx="1e-5" iyy="1e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial></link>')
    urdf = urdf.replace('<link name="pelvis">', carrier + '<link name="pelvis">', 1)
    for name, (lower, upper) in JOINT_RANGES_DEG.items():
        limit = _limit(lower, upper)
        urdf, n = re.subn(rf'<joint name="{name}" type="continuous">(.*?)</joint>',
                          lambda m, name=name, limit=limit:
                          f'<joint name="{name}" type="revolute">{m.group(1)}{limit}</joint>',
                          urdf, count=1)
        assert n == 1, f"gait_sim.model.build_urdf has no continuous joint {name}"
    return urdf
