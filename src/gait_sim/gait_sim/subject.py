"""Virtual subjects and walking tasks: YAML schemas, loading, and derived anthropometry.

Segment masses and lengths follow Winter's tables (Winter 2009, fractions of body
mass M and height H; ``shared/reference/normative-gait.md``). Gait timing follows
walking speed (the same file): stride time and stance fraction are interpolated
from the table :data:`SPEED_TIMING`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Literal

import numpy as np
from kneesim_core.config import ConfigError, StrictModel, load_model
from pydantic import Field, model_validator

CONFIG_DIR = resources.files("gait_sim") / "config"

# Winter's segment fractions: (mass / M, length / H, centre of mass from proximal / length).
HAT = (0.678, 0.288, 0.626)
THIGH = (0.100, 0.245, 0.433)
SHANK = (0.0465, 0.246, 0.433)
FOOT_MASS, FOOT_LENGTH, ANKLE_HEIGHT = 0.0145, 0.152, 0.039

# Walking speed [m/s] -> stride time [s] and stance fraction, from normative-gait.md:
# 0.43-0.50 m/s: cadence 81-85 steps/min, stance ~72 %; 0.6 m/s: stride 1.3-1.4 s,
# stance 65-68 %; 1.3 m/s: 112 steps/min (1.08 s); 1.43 m/s: 0.987 s, toe-off 61 %.
SPEED_TIMING = np.array(
    [
        # speed, stride time, stance fraction
        [0.45, 1.45, 0.72],
        [0.60, 1.35, 0.665],
        [1.00, 1.17, 0.63],
        [1.30, 1.08, 0.615],
        [1.43, 0.99, 0.61],
    ]
)


class Body(StrictModel):
    height_m: float = Field(gt=1.2, lt=2.2, description="standing height H [m]")
    mass_kg: float = Field(gt=30.0, lt=180.0, description="body mass M including the device [kg]")


class Sensors(StrictModel):
    """The device's sensors (the seed's knee: potentiometer and a pylon load cell)."""

    angle_noise_deg: float = Field(default=0.05, ge=0.0, lt=5.0, description="potentiometer noise SD")
    angle_resolution_deg: float = Field(
        default=0.022, ge=0.0, lt=1.0, description="quantisation step (14 bit over 360 deg)"
    )
    velocity_cutoff_hz: float = Field(
        default=25.0, gt=1.0, lt=400.0, description="low-pass of the differentiated angle"
    )
    load_noise_n: float = Field(default=5.0, ge=0.0, lt=200.0, description="load-cell noise SD")
    load_cutoff_hz: float = Field(
        default=15.0, gt=1.0, lt=400.0, description="load-cell amplifier low-pass"
    )


class Prosthesis(StrictModel):
    device_mass_kg: float = Field(
        default=3.0, gt=0.5, lt=10.0, description="knee unit, pylon and foot [kg]"
    )
    knee_coulomb_friction_nm: float = Field(default=1.0, ge=0.0, lt=10.0)
    knee_viscous_friction_nms_per_rad: float = Field(default=0.05, ge=0.0, lt=5.0)
    ankle_stiffness_nm_per_rad: float = Field(
        default=400.0, gt=10.0, lt=5000.0, description="passive prosthetic-foot ankle spring"
    )
    ankle_damping_nms_per_rad: float = Field(default=3.0, ge=0.0, lt=100.0)
    flexion_stop_deg: float = Field(default=120.0, gt=60.0, le=150.0)
    shortening_m: float = Field(
        default=0.01, ge=0.0, lt=0.06, description="prosthetic limb set this much shorter [m]"
    )
    torque_limit_nm: float = Field(default=80.0, gt=0.0, le=300.0, description="motor peak torque")
    sensors: Sensors = Sensors()


class ResidualLimb(StrictModel):
    kind: Literal["able_bodied_adapter", "transfemoral"]
    length_fraction: float = Field(
        gt=0.2, le=1.0, description="residual thigh length / sound thigh length"
    )
    socket_mass_kg: float = Field(default=1.0, ge=0.0, lt=5.0)


class Gait(StrictModel):
    cadence_scale: float = Field(
        default=1.0, gt=0.7, lt=1.3, description="multiplies the normative cadence for the speed"
    )
    stride_time_cv: float = Field(default=0.02, ge=0.0, lt=0.15)
    hip_amplitude_cv: float = Field(default=0.03, ge=0.0, lt=0.2)
    hip_stiffness_nm_per_rad_per_kg: float = Field(default=8.0, gt=0.0, lt=50.0)
    phase_reset_gain: float = Field(
        default=0.0, ge=0.0, le=1.0, description="share of a heel-strike timing error corrected"
    )


class Subject(StrictModel):
    name: str = Field(min_length=1)
    description: str = ""
    body: Body
    prosthesis: Prosthesis = Prosthesis()
    residual_limb: ResidualLimb
    gait: Gait = Gait()


class Task(StrictModel):
    kind: Literal["treadmill", "level_ground"]
    speed_m_s: float = Field(gt=0.3, lt=1.6, description="belt speed, or mean self-selected speed")
    speed_drift_sd_m_s: float = Field(
        default=0.0, ge=0.0, lt=0.5, description="SD of the slow speed drift (level ground)"
    )
    speed_drift_time_constant_s: float = Field(default=20.0, gt=0.5, lt=600.0)
    harness_stiffness_n_per_m: float = Field(
        default=3000.0, gt=0.0, lt=1e5, description="fore-aft tether to the progression frame"
    )
    harness_damping_ns_per_m: float = Field(default=600.0, ge=0.0, lt=1e4)
    handrail_stiffness_n_per_m: float = Field(
        default=0.0, ge=0.0, lt=1e5,
        description="the reactive person's fore-aft hold on the handrails (belt frame)",
    )
    handrail_damping_ns_per_m: float = Field(default=0.0, ge=0.0, lt=1e4)

    @model_validator(mode="after")
    def _treadmill_has_no_drift(self) -> Task:
        if self.kind == "treadmill" and self.speed_drift_sd_m_s > 0:
            raise ValueError("speed_drift_sd_m_s: a treadmill belt runs at a constant speed")
        return self


class TaskFile(StrictModel):
    tasks: dict[str, Task]


def subject_names() -> list[str]:
    """Names of the subjects shipped in the package."""
    return sorted(p.name.removesuffix(".yaml") for p in (CONFIG_DIR / "subjects").iterdir()
                  if p.name.endswith(".yaml"))


def load_subject(name_or_path: str | Path) -> Subject:
    """Load a shipped subject by name (``AB1``) or any subject YAML by path."""
    path = Path(name_or_path)
    if not path.suffix:
        if str(name_or_path) not in subject_names():
            raise ConfigError(
                f"unknown subject {name_or_path!r}; shipped: {', '.join(subject_names())}"
            )
        path = Path(str(CONFIG_DIR / "subjects" / f"{name_or_path}.yaml"))
    return load_model(Subject, path)


def subject_paths(spec: str | Path) -> list[str]:
    """The subjects ``spec`` names: every ``*.yaml`` of a folder (sorted), else ``[spec]`` itself.

    Each one is loaded, so a bad file is refused here, naming the file and the field.

    Raises
    ------
    ConfigError
        If a subject cannot be loaded, or the folder holds no subject YAML.
    """
    path = Path(spec)
    subjects = [str(p) for p in sorted(path.glob("*.yaml"))] if path.is_dir() else [str(spec)]
    if not subjects:
        raise ConfigError(f"{path}: no subject YAML (*.yaml) in the folder")
    for subject in subjects:
        load_subject(subject)
    return subjects


def file_label(name_or_path: str | Path) -> str:
    """The subject's ``name``, made safe for a file name: what output files are named by.

    A subject given as a path (``path/to/H1.yaml``) is labelled by the name in the
    file, never by the path. Characters other than letters, digits, ``.``, ``_``
    and ``-`` become ``_``.

    Raises
    ------
    ConfigError
        If the subject cannot be loaded.
    """
    return re.sub(r"[^A-Za-z0-9._-]+", "_", load_subject(name_or_path).name)


def load_task(name: str, path: str | Path | None = None) -> Task:
    """Load a task by name from ``tasks.yaml`` (the packaged one unless ``path`` is given)."""
    path = Path(path) if path else Path(str(CONFIG_DIR / "tasks.yaml"))
    tasks = load_model(TaskFile, path).tasks
    if name not in tasks:
        raise ConfigError(f"{path}: tasks: no task {name!r}; known: {', '.join(tasks)}")
    return tasks[name]


@dataclass(frozen=True)
class Segment:
    """A rigid segment: mass [kg], length [m], centre of mass from its proximal joint [m]."""

    mass: float
    length: float
    com: float

    @property
    def inertia(self) -> float:
        """Sagittal moment of inertia about the centre of mass [kg m^2] (a uniform rod)."""
        return self.mass * self.length**2 / 12.0


@dataclass(frozen=True)
class Anthropometry:
    """Segments of the planar model, derived from a :class:`Subject`."""

    hat: Segment
    sound_thigh: Segment
    sound_shank: Segment
    sound_foot: Segment
    residual_thigh: Segment  # residual limb + socket + knee unit, knee at the sound-knee height
    pylon: Segment
    prosthetic_foot: Segment
    foot_length: float
    ankle_height: float
    heel_offset: float  # ankle joint to heel, along the foot [m]

    @property
    def leg_length(self) -> float:
        """Hip joint to the ground with the leg straight [m]."""
        return self.sound_thigh.length + self.sound_shank.length + self.ankle_height


def anthropometry(subject: Subject) -> Anthropometry:
    """Winter's segments for the subject, with the prosthesis replacing shank and foot."""
    M, H = subject.body.mass_kg, subject.body.height_m
    device = subject.prosthesis.device_mass_kg
    thigh = Segment(THIGH[0] * M, THIGH[1] * H, THIGH[2] * THIGH[1] * H)
    shank = Segment(SHANK[0] * M, SHANK[1] * H, SHANK[2] * SHANK[1] * H)
    foot_length, ankle_height = FOOT_LENGTH * H, ANKLE_HEIGHT * H
    foot = Segment(FOOT_MASS * M, foot_length, 0.5 * foot_length)

    limb = subject.residual_limb
    # The residual thigh keeps its share of thigh mass; socket and the knee unit (40 % of
    # the device) sit at the distal end. The prosthetic knee is aligned with the sound knee.
    residual_mass = thigh.mass * limb.length_fraction
    knee_unit = 0.4 * device
    residual_thigh_mass = residual_mass + limb.socket_mass_kg + knee_unit
    residual_com = (
        residual_mass * 0.433 * limb.length_fraction * thigh.length
        + (limb.socket_mass_kg + knee_unit) * 0.85 * thigh.length
    ) / residual_thigh_mass
    residual_thigh = Segment(residual_thigh_mass, thigh.length, residual_com)
    # Prosthetists set a transfemoral limb slightly short for swing clearance.
    pylon_length = shank.length - subject.prosthesis.shortening_m
    pylon = Segment(0.35 * device, pylon_length, 0.4 * pylon_length)
    prosthetic_foot = Segment(0.25 * device, foot_length, 0.5 * foot_length)

    # Whatever the legs do not carry belongs to the trunk, so the total is the body mass.
    legs = (thigh.mass + shank.mass + foot.mass + residual_thigh.mass + pylon.mass
            + prosthetic_foot.mass)
    hat = Segment(M - legs, HAT[1] * H, HAT[2] * HAT[1] * H)
    return Anthropometry(hat, thigh, shank, foot, residual_thigh, pylon, prosthetic_foot,
                         foot_length, ankle_height, 0.25 * foot_length)


def gait_timing(speed_m_s: float, cadence_scale: float = 1.0) -> tuple[float, float]:
    """Expected stride time [s] and stance fraction at a walking speed."""
    speed, stride, stance = SPEED_TIMING.T
    return (float(np.interp(speed_m_s, speed, stride)) / cadence_scale,
            float(np.interp(speed_m_s, speed, stance)))


def body_weight_n(subject: Subject) -> float:
    """Body weight [N] of a subject, as the plant computes it (:attr:`gait_sim.plant.Plant.body_weight`).

    What fsm_ic scales its load thresholds by; the launchers pass it as fsm_ic's
    ``body_weight_n`` parameter.
    """
    return subject.body.mass_kg * 9.81
