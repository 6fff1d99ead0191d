"""Fault injection between the plant and its sensors and motor (plain Python, no rclpy).

A :class:`FaultInjector` sits where a real device's faults happen: between
:class:`gait_sim.plant.Plant`'s ideal sensor sample and what is published
(:meth:`FaultInjector.sense`), and between the torque command and the motor
(:meth:`FaultInjector.actuate`). The physics is not touched.

Fault classes (``kind``; ``magnitude`` in the unit given):

=================  ==================================================================
load_dropout       the load cell's message is lost (no magnitude): no sample is complete
load_bias          load cell offset [N]
load_drift         load cell offset growing from the fault's start [N/s]
encoder_noise      Gaussian noise burst on the knee angle, sd [rad]
encoder_frozen     the angle stays at its value at the fault's start, velocity 0 (no magnitude)
encoder_spikes     with probability ``probability`` per sample the angle jumps by +-magnitude [rad]
latency            every sample is delayed [s] (rounded to whole samples)
torque_saturation  the motor saturates at +-magnitude [Nm]
weak_motor         the motor delivers magnitude (0..1] times the command
=================  ==================================================================

Each fault is active on ``start_s <= t < start_s + duration_s`` of simulated
time. The configuration is YAML (``faults: [{kind, start_s, duration_s,
magnitude, probability}]``) validated at load, and noise is seeded, so a run
with faults is as repeatable as one without.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np
from kneesim_core.config import StrictModel, load_model, validate_mapping
from kneesim_core.sample import SensorSample
from pydantic import Field, model_validator

FaultKind = Literal["load_dropout", "load_bias", "load_drift", "encoder_noise", "encoder_frozen",
                    "encoder_spikes", "latency", "torque_saturation", "weak_motor"]
FAULT_KINDS: tuple[str, ...] = FaultKind.__args__  # type: ignore[attr-defined]
SENSOR_FAULTS = frozenset(FAULT_KINDS[:7])
# Faults whose magnitude is meaningless, and the admissible magnitude range of the others.
NO_MAGNITUDE = frozenset({"load_dropout", "encoder_frozen"})
MAGNITUDE_RANGE = {
    "load_bias": (-5000.0, 5000.0), "load_drift": (-5000.0, 5000.0), "encoder_noise": (0.0, 1.0),
    "encoder_spikes": (0.0, math.pi), "latency": (0.0, 1.0), "torque_saturation": (0.0, 1000.0),
    "weak_motor": (0.0, 1.0),
}


class FaultSpec(StrictModel):
    """One fault: its class, when it is active [s of sim time] and how strong it is."""

    kind: FaultKind
    start_s: float = Field(ge=0.0, allow_inf_nan=False)
    duration_s: float = Field(gt=0.0, allow_inf_nan=False)
    magnitude: float = Field(default=0.0, allow_inf_nan=False)
    probability: float = Field(default=0.05, ge=0.0, le=1.0)  # encoder_spikes: per sample

    @model_validator(mode="after")
    def _magnitude_in_range(self) -> FaultSpec:
        if self.kind in MAGNITUDE_RANGE:
            low, high = MAGNITUDE_RANGE[self.kind]
            if not low <= self.magnitude <= high or (self.kind == "weak_motor" and self.magnitude == 0.0):
                raise ValueError(f"magnitude {self.magnitude} of {self.kind} outside [{low:g}, {high:g}]"
                                 + (" (0 excluded)" if self.kind == "weak_motor" else ""))
        return self

    def active(self, t: float) -> bool:
        return self.start_s <= t < self.start_s + self.duration_s


class FaultsConfig(StrictModel):
    """The ``faults:`` list of a fault file."""

    faults: tuple[FaultSpec, ...] = ()


def load_faults(path: str | Path) -> tuple[FaultSpec, ...]:
    """Read and validate a fault YAML file; raises :class:`kneesim_core.config.ConfigError` naming the field."""
    return load_model(FaultsConfig, path).faults


def fault_from_mapping(data: dict, source: str = "<fault>") -> FaultSpec:
    """Validate one fault given as a mapping (a run-time parameter request); ConfigError if it is bad."""
    return validate_mapping(FaultSpec, data, source)


class FaultInjector:
    """Applies a set of faults to sensor samples and torque commands.

    Parameters
    ----------
    faults : sequence of FaultSpec
        The faults of the run; more can be :meth:`add`-ed while it runs.
    dt : float
        Sample period [s] (latency is a whole number of samples).
    seed : int
        Seed of the noise and spike draws.
    """

    def __init__(self, faults: Sequence[FaultSpec] = (), dt: float = 1e-3, seed: int = 0) -> None:
        self.faults: list[FaultSpec] = list(faults)
        self.dt = dt
        self._rng = np.random.default_rng(seed)
        self._frozen: dict[int, SensorSample] = {}  # by fault index: the sample at its start
        self._delayed: deque[SensorSample] = deque()
        self.counts = dict.fromkeys(FAULT_KINDS, 0)  # samples or commands each class changed

    def add(self, fault: FaultSpec) -> None:
        self.faults.append(fault)

    def active(self, t: float) -> list[str]:
        """Kinds of the faults active at ``t`` [s]."""
        return [f.kind for f in self.faults if f.active(t)]

    def sense(self, sample: SensorSample) -> tuple[list[SensorSample], bool]:
        """What the sensors deliver at ``sample.t``.

        Returns
        -------
        samples : list of SensorSample
            The samples that reach the bus now, oldest first: none while a
            latency fills its delay line, several when it ends.
        load_lost : bool
            True if the load cell's half of these samples is lost (dropout).
        """
        t = sample.t
        load_lost = False
        delay = 0
        for i, fault in enumerate(self.faults):
            if not fault.active(t):
                self._frozen.pop(i, None)
                continue
            kind = fault.kind
            if kind == "latency":
                delay = max(delay, round(fault.magnitude / self.dt))
                continue
            if kind not in SENSOR_FAULTS:
                continue
            self.counts[kind] += 1
            if kind == "load_dropout":
                load_lost = True
            elif kind == "load_bias":
                sample = sample._replace(pylon_load=sample.pylon_load + fault.magnitude)
            elif kind == "load_drift":
                sample = sample._replace(pylon_load=sample.pylon_load + fault.magnitude * (t - fault.start_s))
            elif kind == "encoder_noise":
                sample = sample._replace(knee_angle=sample.knee_angle + self._rng.normal(0.0, fault.magnitude))
            elif kind == "encoder_frozen":
                held = self._frozen.setdefault(i, sample)
                sample = sample._replace(knee_angle=held.knee_angle, knee_velocity=0.0)
            elif kind == "encoder_spikes" and self._rng.random() < fault.probability:
                jump = fault.magnitude * self._rng.choice((-1.0, 1.0))
                sample = sample._replace(knee_angle=sample.knee_angle + jump)
        self._delayed.append(sample)
        if delay:
            self.counts["latency"] += 1
        out = []
        # Deliver what is at least `delay` samples old; once the latency ends the backlog goes out at once.
        while self._delayed and t - self._delayed[0].t >= delay * self.dt - 1e-12:
            out.append(self._delayed.popleft())
        return out, load_lost

    def actuate(self, torque_nm: float, t: float) -> float:
        """The torque [Nm] the motor delivers at ``t`` [s] for the command ``torque_nm``."""
        for fault in self.faults:
            if not fault.active(t):
                continue
            if fault.kind == "torque_saturation" and abs(torque_nm) > fault.magnitude:
                torque_nm = math.copysign(fault.magnitude, torque_nm)
                self.counts["torque_saturation"] += 1
            elif fault.kind == "weak_motor":
                torque_nm *= fault.magnitude
                self.counts["weak_motor"] += 1
        return torque_nm
