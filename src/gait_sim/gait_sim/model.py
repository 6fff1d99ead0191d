"""URDF of the planar human-prosthesis model, generated from a subject's anthropometry.

Frames: x forward, z up, y lateral. Every revolute joint turns about the y axis,
so the model stays in the sagittal plane. Joint signs: hip flexion, knee flexion
and ankle dorsiflexion are positive on both sides.

Chain::

    world --slide_x (prismatic, x)--> cart --slide_z (prismatic, z)--> pelvis (HAT, upright)
    pelvis --hip_sound--> sound_thigh --knee_sound--> sound_shank --ankle_sound--> sound_foot
    pelvis --hip_prosthetic--> residual_thigh (+ socket, knee unit)
           --knee_prosthetic--> pylon --ankle_prosthetic--> prosthetic_foot

With the scripted person the trunk's pitch is not a degree of freedom: a
harness-like constraint holds the trunk upright, while the pelvis moves freely
up-down and fore-aft under the foot-ground contact forces. Only the feet collide,
each through a heel and a ball sphere.

With a free trunk (``build_urdf(..., free_trunk=True)``, the reactive person) the
pelvis link keeps only a small mass at the hip axis and the head-arms-trunk hangs
from it on a ninth joint, ``trunk_pitch``, listed last so that the first eight
joints keep their indices::

    pelvis --trunk_pitch--> trunk (HAT, pitch free)

The hip joints still turn relative to the upright pelvis link, so their angles
are the thighs' angles from the vertical. ``trunk_pitch`` turns about +y (forward
lean positive, the hips' axis reversed), and the plant applies the sum of the hip
torques on it as well: the torques on the pelvis link cancel, its pitch constraint
carries no torque (every joint on it turns about the same axis, and its centre of
mass lies on that axis), and the hips act between thigh and trunk as a person's do.
"""

from __future__ import annotations

from gait_sim.subject import Anthropometry, Segment

JOINTS = (
    "slide_x", "slide_z",
    "hip_sound", "knee_sound", "ankle_sound",
    "hip_prosthetic", "knee_prosthetic", "ankle_prosthetic",
)
TRUNK_JOINT = "trunk_pitch"  # the ninth joint of a free-trunk model
PELVIS_MASS_KG = 1.0  # what the pelvis link keeps of the HAT in a free-trunk model
FOOT_WIDTH_M = 0.09
HIP_HALF_WIDTH_M = 0.09
SOLE_SPHERE_RADIUS_M = 0.01  # heel and ball contact spheres of the feet
# Per contact sphere. Softer and less damped than the 1e5 N/m, 6e3 Ns/m of the former box
# sole: the damping force C*v at touch-down is the landing's impact: with 5e3 Ns/m on the
# spheres, a third of the level-ground strides loaded the prosthesis above 1.3 BW. The plant
# and the deep-RL environment set them on the feet.
SOLE_STIFFNESS_N_PER_M, SOLE_DAMPING_NS_PER_M = 5e4, 3e3
FALL_HEIGHT_FRACTION = 0.6  # pelvis below 60 % of leg length counts as a fall (plant and DRL env)


def _inertial(mass: float, com_z: float, izz: float, com_x: float = 0.0) -> str:
    # A planar model needs only the y-axis inertia; the others are set equal so that
    # the solver sees a well-conditioned body.
    i = max(izz, 1e-5)
    return (
        f'<inertial><origin xyz="{com_x:.5f} 0 {com_z:.5f}"/><mass value="{mass:.5f}"/>'
        f'<inertia ixx="{i:.6f}" iyy="{i:.6f}" izz="{i:.6f}" ixy="0" ixz="0" iyz="0"/></inertial>'
    )


def _rod_link(name: str, segment: Segment) -> str:
    visual = (
        f'<visual><origin xyz="0 0 {-segment.length / 2:.5f}"/>'
        f'<geometry><cylinder radius="0.04" length="{segment.length:.5f}"/></geometry></visual>'
    )
    return f'<link name="{name}">{_inertial(segment.mass, -segment.com, segment.inertia)}{visual}</link>'


def _foot_link(name: str, segment: Segment, anthro: Anthropometry) -> str:
    # Box from heel to toe, its sole at the ankle height below the ankle joint. It is only
    # seen: the foot touches the ground through two spheres under its heel and its ball.
    # A box sole pressed the ground through whichever of its corners and edges Bullet's
    # box-plane manifold held, and at foot flat the toe edge entered contact already as deep
    # as the heel: the ground force jumped by 1-1.8 BW within one step, and the load cell
    # read 1.3-1.5 BW loading peaks (benchmarks/load_peak.py).
    cx = segment.length / 2 - anthro.heel_offset
    cz = -anthro.ankle_height / 2
    box = f'<box size="{segment.length:.5f} {FOOT_WIDTH_M} {anthro.ankle_height:.5f}"/>'
    shape = f'<origin xyz="{cx:.5f} 0 {cz:.5f}"/><geometry>{box}</geometry>'
    r = SOLE_SPHERE_RADIUS_M
    sphere_z = r - anthro.ankle_height
    spheres = "".join(
        f'<collision><origin xyz="{x:.5f} 0 {sphere_z:.5f}"/><geometry><sphere radius="{r:.5f}"/></geometry>'
        "</collision>"
        for x in (r - anthro.heel_offset, segment.length - anthro.heel_offset - r)
    )
    return (
        f'<link name="{name}">{_inertial(segment.mass, cz, segment.inertia, cx)}'
        f"<visual>{shape}</visual>{spheres}</link>"
    )


def _joint(name: str, kind: str, parent: str, child: str, xyz: tuple[float, float, float],
           axis: str, limits: tuple[float, float] | None = None) -> str:
    limit = ""
    if limits is not None:
        limit = f'<limit lower="{limits[0]:.5f}" upper="{limits[1]:.5f}" effort="1000" velocity="50"/>'
    return (
        f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{xyz[0]:.5f} {xyz[1]:.5f} {xyz[2]:.5f}"/><axis xyz="{axis}"/>{limit}</joint>'
    )


def build_urdf(anthro: Anthropometry, knee_flexion_stop_rad: float, free_trunk: bool = False) -> str:
    """The model as URDF text; the prosthetic knee's hard stops are URDF joint limits.

    ``free_trunk`` adds the trunk's pitch joint (module docstring).
    """
    hat = anthro.hat
    trunk_visual = (f'<visual><origin xyz="0 0 {hat.length / 2:.5f}"/><geometry><box size="0.2 0.3 '
                    f'{hat.length:.5f}"/></geometry></visual>')
    if free_trunk:
        pelvis = f'<link name="pelvis">{_inertial(PELVIS_MASS_KG, 0.0, 1e-3)}</link>'
    else:
        # The pelvis link frame sits at the hip joints; the HAT's centre of mass above them.
        pelvis = f'<link name="pelvis">{_inertial(hat.mass, hat.com, hat.inertia)}{trunk_visual}</link>'
    links = [
        '<link name="world"/>',
        f'<link name="cart">{_inertial(0.01, 0.0, 1e-5)}</link>',
        pelvis,
        _rod_link("sound_thigh", anthro.sound_thigh),
        _rod_link("sound_shank", anthro.sound_shank),
        _foot_link("sound_foot", anthro.sound_foot, anthro),
        _rod_link("residual_thigh", anthro.residual_thigh),
        _rod_link("pylon", anthro.pylon),
        _foot_link("prosthetic_foot", anthro.prosthetic_foot, anthro),
    ]
    thigh, shank = anthro.sound_thigh.length, anthro.sound_shank.length
    flexion, extension = "0 -1 0", "0 1 0"  # hip flexion / knee flexion about the y axis
    joints = [
        _joint("slide_x", "prismatic", "world", "cart", (0, 0, 0), "1 0 0", (-1e4, 1e4)),
        _joint("slide_z", "prismatic", "cart", "pelvis", (0, 0, 0), "0 0 1", (-1e3, 1e3)),
        _joint("hip_sound", "continuous", "pelvis", "sound_thigh", (0, HIP_HALF_WIDTH_M, 0),
               flexion),
        _joint("knee_sound", "continuous", "sound_thigh", "sound_shank", (0, 0, -thigh), extension),
        _joint("ankle_sound", "continuous", "sound_shank", "sound_foot", (0, 0, -shank), flexion),
        _joint("hip_prosthetic", "continuous", "pelvis", "residual_thigh",
               (0, -HIP_HALF_WIDTH_M, 0), flexion),
        _joint("knee_prosthetic", "revolute", "residual_thigh", "pylon", (0, 0, -thigh), extension,
               (0.0, knee_flexion_stop_rad)),
        _joint("ankle_prosthetic", "continuous", "pylon", "prosthetic_foot",
               (0, 0, -anthro.pylon.length), flexion),
    ]
    if free_trunk:
        trunk_mass = hat.mass - PELVIS_MASS_KG
        links.append(f'<link name="trunk">{_inertial(trunk_mass, hat.com, hat.inertia)}{trunk_visual}</link>')
        # Axis +y: forward lean is positive.
        joints.append(_joint(TRUNK_JOINT, "continuous", "pelvis", "trunk", (0, 0, 0), extension))
    return '<?xml version="1.0"?><robot name="human_prosthesis">' + "".join(links + joints) + "</robot>"
