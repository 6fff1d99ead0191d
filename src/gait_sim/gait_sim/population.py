"""A virtual population: subjects drawn from stated distributions (``config/population.yaml``).

:func:`sample_subjects` draws ``n`` subjects of one kind (``ab``: able-bodied with a
bypass adapter, ``tf``: transfemoral) and :func:`write_subjects` writes each as a
subject YAML and loads it back with :func:`gait_sim.subject.load_subject`, so a
sampled subject is validated exactly like a shipped one.

Draws are deterministic per (seed, kind, index): subject ``i`` of seed ``s`` comes from
``numpy.random.default_rng([s, k, i])`` (``k`` the kind's number in :data:`KIND_STREAMS`,
so that subject ``i`` of ``ab`` and of ``tf`` are independent draws), so it is the same
whatever ``n`` is, and the first three of ``--n 20`` are the three of ``--n 3``. Per subject, in this order:
sex (``male_fraction``), height and body-mass index of that sex (mass = BMI x H^2,
the device included), residual-limb length, socket and device mass, gait
(cadence scale, stride-time and hip-amplitude variability), knee friction and the
ankle stiffness per kg of body mass.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from kneesim_core.config import ConfigError, StrictModel, load_model
from pydantic import Field, model_validator

from gait_sim.subject import Subject, load_subject

POPULATION_PATH = Path(str(resources.files("gait_sim") / "config" / "population.yaml"))
KIND_STREAMS = {"ab": 0, "tf": 1}  # separate random streams per kind of subject
MAX_REJECTIONS = 1000  # draws of a truncated normal before giving up (bounds far in the tail)


class Normal(StrictModel):
    """A normal distribution truncated to [low, high] by rejection."""

    dist: Literal["normal"]
    mean: float
    sd: float = Field(gt=0.0)
    low: float = -np.inf
    high: float = np.inf
    source: str = ""

    @model_validator(mode="after")
    def _bounds_around_mean(self) -> Normal:
        if not self.low < self.mean < self.high:
            raise ValueError(f"need low < mean < high, got {self.low}, {self.mean}, {self.high}")
        return self

    def draw(self, rng: np.random.Generator) -> float:
        for _ in range(MAX_REJECTIONS):
            value = rng.normal(self.mean, self.sd)
            if self.low <= value <= self.high:
                return float(value)
        raise ConfigError(f"normal({self.mean}, {self.sd}) has no mass in [{self.low}, {self.high}]")


class Uniform(StrictModel):
    dist: Literal["uniform"]
    low: float
    high: float
    source: str = ""

    @model_validator(mode="after")
    def _ordered(self) -> Uniform:
        if not self.low < self.high:
            raise ValueError(f"need low < high, got {self.low}, {self.high}")
        return self

    def draw(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.low, self.high))


class Fixed(StrictModel):
    dist: Literal["fixed"]
    value: float
    source: str = ""

    def draw(self, rng: np.random.Generator) -> float:
        return self.value


Distribution = Annotated[Normal | Uniform | Fixed, Field(discriminator="dist")]


class PerSex(StrictModel):
    male: Distribution
    female: Distribution
    source: str = Field(min_length=1)


class Share(StrictModel):
    value: float = Field(ge=0.0, le=1.0)
    source: str = Field(min_length=1)


class Kind(StrictModel):
    """The distributions of one kind of subject; every one must state its source."""

    description: str
    residual_limb_kind: Literal["able_bodied_adapter", "transfemoral"]
    male_fraction: Share
    height_m: PerSex
    bmi_kg_m2: PerSex
    residual_limb_length_fraction: Distribution
    socket_mass_kg: Distribution
    device_mass_kg: Distribution
    cadence_scale: Distribution
    stride_time_cv: Distribution
    hip_amplitude_cv: Distribution
    knee_coulomb_friction_nm: Distribution
    knee_viscous_friction_nms_per_rad: Distribution
    ankle_stiffness_nm_per_rad_per_kg: Distribution
    fixed: dict[str, dict[str, Any]] = {}

    @model_validator(mode="after")
    def _sources_stated(self) -> Kind:
        for name in type(self).model_fields:
            value = getattr(self, name)
            if hasattr(value, "dist") and not value.source:
                raise ValueError(f"{name}: state the distribution's source")
        return self


class Population(StrictModel):
    kinds: dict[Literal["ab", "tf"], Kind]


def load_population(path: str | Path | None = None) -> Population:
    """The population distributions (the packaged ``config/population.yaml`` by default)."""
    return load_model(Population, path or POPULATION_PATH)


def _round(value: float, digits: int) -> float:
    return float(round(value, digits))


def draw_subject(kind: Kind, kind_name: str, seed: int, index: int) -> dict[str, Any]:
    """The subject mapping of subject ``index`` of ``seed`` (the layout of a subject YAML)."""
    rng = np.random.default_rng([seed, KIND_STREAMS[kind_name], index])
    male = bool(rng.uniform() < kind.male_fraction.value)
    sex = "male" if male else "female"
    height = getattr(kind.height_m, sex).draw(rng)
    bmi = getattr(kind.bmi_kg_m2, sex).draw(rng)
    mass = bmi * height**2
    limb = kind.residual_limb_length_fraction.draw(rng)
    socket = kind.socket_mass_kg.draw(rng)
    device = kind.device_mass_kg.draw(rng)
    cadence = kind.cadence_scale.draw(rng)
    stride_cv = kind.stride_time_cv.draw(rng)
    hip_cv = kind.hip_amplitude_cv.draw(rng)
    coulomb = kind.knee_coulomb_friction_nm.draw(rng)
    viscous = kind.knee_viscous_friction_nms_per_rad.draw(rng)
    ankle = kind.ankle_stiffness_nm_per_rad_per_kg.draw(rng) * mass
    name = f"{kind_name.upper()}s{seed}n{index:03d}"
    prosthesis = {
        "device_mass_kg": _round(device, 2),
        "knee_coulomb_friction_nm": _round(coulomb, 3),
        "knee_viscous_friction_nms_per_rad": _round(viscous, 4),
        "ankle_stiffness_nm_per_rad": _round(ankle, 1),
        **kind.fixed.get("prosthesis", {}),
    }
    return {
        "name": name,
        "description": (f"sampled {kind.description}: {sex}, {height:.2f} m, BMI {bmi:.1f} "
                        f"(population.yaml kind {kind_name}, seed {seed}, subject {index})"),
        "body": {"height_m": _round(height, 3), "mass_kg": _round(mass, 1),
                 **kind.fixed.get("body", {})},
        "prosthesis": prosthesis,
        "residual_limb": {"kind": kind.residual_limb_kind, "length_fraction": _round(limb, 3),
                          "socket_mass_kg": _round(socket, 2), **kind.fixed.get("residual_limb", {})},
        "gait": {"cadence_scale": _round(cadence, 3), "stride_time_cv": _round(stride_cv, 4),
                 "hip_amplitude_cv": _round(hip_cv, 4), **kind.fixed.get("gait", {})},
    }


def sample_subjects(
    n: int, seed: int, kind: Literal["ab", "tf"], population: Population | None = None
) -> list[dict[str, Any]]:
    """``n`` subject mappings of ``kind`` drawn with ``seed`` (see the module docstring)."""
    if n < 1:
        raise ValueError(f"n must be at least 1, got {n}")
    population = population or load_population()
    if kind not in population.kinds:
        raise ConfigError(f"population: kinds: no kind {kind!r}; known: {', '.join(population.kinds)}")
    return [draw_subject(population.kinds[kind], kind, seed, i) for i in range(n)]


def write_subjects(subjects: list[dict[str, Any]], out: str | Path) -> list[tuple[Path, Subject]]:
    """Write each mapping to ``out/<name>.yaml`` and load it back like a shipped subject.

    Raises
    ------
    ConfigError
        If a draw fails the subject schema (naming the file and the field).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for data in subjects:
        path = out / f"{data['name']}.yaml"
        header = f"# Virtual subject {data['name']}: {data['description']}.\n"
        path.write_text(header + yaml.safe_dump(data, sort_keys=False))
        try:
            written.append((path, load_subject(path)))
        except ConfigError:
            path.unlink()  # an invalid draw is not left behind as a subject file
            raise
    return written
