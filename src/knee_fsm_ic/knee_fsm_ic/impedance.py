"""Gait phases, the 12 impedance parameters and the impedance law.

Units follow the PICE seed (Li et al. 2022) because the tuner's action
increments are defined in them: stiffness K [Nm/deg], equilibrium angle
theta_e [deg], damping C [Nms/deg]. Sensor inputs arrive in SI (rad, rad/s)
and are converted here, at the single place where the law is evaluated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from kneesim_core.phases import IMPEDANCE_PARAMS, IMPEDANCE_SHAPE, Phase
from kneesim_core.phases import PHASE_NAMES as PHASE_NAMES  # re-exported for the controller's modules

DEFAULT_TORQUE_LIMIT_NM = 80.0  # the seed's device: DC motor + ball screw, 80 Nm peak


@dataclass(frozen=True, slots=True)
class PhaseImpedance:
    """Impedance of one phase: K [Nm/deg], theta_e [deg], C [Nms/deg]."""

    stiffness: float
    equilibrium: float
    damping: float

    def as_array(self) -> np.ndarray:
        """``[K, theta_e, C]``, shape (3,)."""
        return np.array([self.stiffness, self.equilibrium, self.damping])


@dataclass(frozen=True, slots=True)
class ImpedanceBounds:
    """Admissible ranges ``(low, high)``, the same for every phase.

    The values live in the controller configuration only (``impedance_bounds`` of
    ``config/controller.yaml``, see :meth:`knee_fsm_ic.settings.BoundsSettings.to_bounds`).
    """

    stiffness: tuple[float, float]
    equilibrium: tuple[float, float]
    damping: tuple[float, float]

    def violation(self, value: PhaseImpedance) -> str | None:
        """A reason why ``value`` is not admissible, or None if it is."""
        for name, (low, high) in (
            ("stiffness", self.stiffness),
            ("equilibrium", self.equilibrium),
            ("damping", self.damping),
        ):
            x = getattr(value, name)
            if not math.isfinite(x):
                return f"{name} is not finite ({x})"
            if not low <= x <= high:
                return f"{name} {x:.6g} outside [{low:g}, {high:g}]"
        return None

    def as_array(self) -> np.ndarray:
        """Rows low and high, columns ``[K, theta_e, C]``: shape (2, 3)."""
        return np.array([self.stiffness, self.equilibrium, self.damping]).T

    @classmethod
    def from_array(cls, values: np.ndarray) -> ImpedanceBounds:
        """Inverse of :meth:`as_array`.

        Raises
        ------
        ValueError
            If ``values`` is not (2, 3), not finite, a low end is above its high end, or
            a stiffness or damping bound is negative.
        """
        values = np.asarray(values, dtype=float)
        if values.shape != (2, len(IMPEDANCE_PARAMS)) or not np.isfinite(values).all():
            raise ValueError(f"bounds must be (2, {len(IMPEDANCE_PARAMS)}) finite values, got {values.shape}")
        if (values[0] > values[1]).any() or values[0, 0] < 0 or values[0, 2] < 0:
            raise ValueError(f"bounds must be ordered, stiffness and damping not negative: {values.tolist()}")
        low, high = values
        return cls(*((float(lo), float(hi)) for lo, hi in zip(low, high, strict=True)))

    def clip(self, value: PhaseImpedance) -> PhaseImpedance:
        """The nearest admissible impedance (componentwise)."""
        return PhaseImpedance(
            float(np.clip(value.stiffness, *self.stiffness)),
            float(np.clip(value.equilibrium, *self.equilibrium)),
            float(np.clip(value.damping, *self.damping)),
        )


@dataclass(frozen=True, slots=True)
class ImpedanceSet:
    """The twelve parameters: one :class:`PhaseImpedance` per phase, indexed by :class:`Phase`."""

    phases: tuple[PhaseImpedance, PhaseImpedance, PhaseImpedance, PhaseImpedance]

    def __getitem__(self, phase: Phase) -> PhaseImpedance:
        return self.phases[phase]

    def replace(self, phase: Phase, value: PhaseImpedance) -> ImpedanceSet:
        phases = list(self.phases)
        phases[phase] = value
        return ImpedanceSet(tuple(phases))  # type: ignore[arg-type]

    def as_array(self) -> np.ndarray:
        """Row per phase (STF, STE, SWF, SWE), columns ``[K, theta_e, C]``: shape (4, 3)."""
        return np.array([p.as_array() for p in self.phases])

    @classmethod
    def from_array(cls, values: np.ndarray) -> ImpedanceSet:
        """Inverse of :meth:`as_array`; ``values`` has shape (4, 3)."""
        values = np.asarray(values, dtype=float)
        if values.shape != IMPEDANCE_SHAPE:
            raise ValueError(f"impedance array must have shape {IMPEDANCE_SHAPE}, got {values.shape}")
        return cls(tuple(PhaseImpedance(*map(float, row)) for row in values))  # type: ignore[arg-type]

    def violation(self, bounds: ImpedanceBounds) -> str | None:
        for phase in Phase:
            reason = bounds.violation(self.phases[phase])
            if reason is not None:
                return f"{phase.name}: {reason}"
        return None


def impedance_torque(
    value: PhaseImpedance,
    knee_angle: float,
    knee_velocity: float,
    torque_limit: float = DEFAULT_TORQUE_LIMIT_NM,
) -> float:
    """tau = K (theta_e - theta) - C omega, saturated at +-torque_limit.

    Parameters
    ----------
    value : PhaseImpedance
        K [Nm/deg], theta_e [deg], C [Nms/deg].
    knee_angle : float
        Knee flexion [rad], positive in flexion.
    knee_velocity : float
        Knee flexion velocity [rad/s].
    torque_limit : float
        Saturation [Nm].

    Returns
    -------
    float
        Knee torque [Nm], positive in the flexion direction.
    """
    theta_deg = math.degrees(knee_angle)
    omega_deg = math.degrees(knee_velocity)
    tau = value.stiffness * (value.equilibrium - theta_deg) - value.damping * omega_deg
    return min(max(tau, -torque_limit), torque_limit)


class ImpedanceHolder:
    """The impedance set in force, guarded by bounds, and the saturated law.

    Shared by every controller that applies the impedance law (the FSM
    controller and the ground-truth reference), so that updates are accepted
    or refused the same way everywhere: an out-of-bounds update is refused
    with a reason naming the phase and parameter, and the last valid set stays
    in force.

    Parameters
    ----------
    initial : ImpedanceSet
        The set in force at start; must lie inside ``bounds``.
    bounds : ImpedanceBounds
        Admissible ranges for every update.
    torque_limit : float
        Saturation of the commanded torque [Nm], > 0.

    Raises
    ------
    ValueError
        If ``initial`` is out of bounds or ``torque_limit`` is not positive.
    """

    def __init__(
        self,
        initial: ImpedanceSet,
        bounds: ImpedanceBounds,
        torque_limit: float = DEFAULT_TORQUE_LIMIT_NM,
    ) -> None:
        reason = initial.violation(bounds)
        if reason is not None:
            raise ValueError(f"initial impedance out of bounds: {reason}")
        if not torque_limit > 0.0:
            raise ValueError(f"torque_limit must be positive, got {torque_limit}")
        self._impedance = initial
        self.bounds = bounds
        self.torque_limit = float(torque_limit)
        self.refused_updates = 0

    @property
    def impedance(self) -> ImpedanceSet:
        """The set in force."""
        return self._impedance

    def set_impedance(self, new: ImpedanceSet) -> tuple[bool, str | None]:
        """Replace all twelve parameters, or none.

        Returns
        -------
        accepted : bool
            True if ``new`` is now in force.
        reason : str or None
            Why it was refused (phase, parameter, value and range), None if accepted.
        """
        reason = new.violation(self.bounds)
        if reason is not None:
            self.refused_updates += 1
            return False, reason
        self._impedance = new
        return True, None

    def set_phase_impedance(self, phase: Phase, value: PhaseImpedance) -> tuple[bool, str | None]:
        """Replace the three parameters of one phase; see :meth:`set_impedance`."""
        reason = self.bounds.violation(value)
        if reason is not None:
            self.refused_updates += 1
            return False, f"{Phase(phase).name}: {reason}"
        self._impedance = self._impedance.replace(phase, value)
        return True, None

    def torque(self, phase: Phase, knee_angle: float, knee_velocity: float) -> float:
        """Saturated impedance torque [Nm] of ``phase`` at angle [rad] and velocity [rad/s]."""
        return impedance_torque(
            self._impedance.phases[phase], knee_angle, knee_velocity, self.torque_limit
        )
