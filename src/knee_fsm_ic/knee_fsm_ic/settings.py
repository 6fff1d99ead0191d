"""Validated configuration of the FSM impedance controller (``config/controller.yaml``).

Every number the controller uses lives in the YAML file and is checked here:
units are in the field names (``_deg``, ``_deg_s``, ``_s``, ``_nm``,
``_fraction``), unknown keys and out-of-range values are refused with a
:class:`kneesim_core.config.ConfigError` naming the field. The impedance defaults
are plausible values from other labs' powered knees (pice-parameters.md),
meant to be retuned against the plant, not constants of the method.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import numpy as np
from kneesim_core.config import StrictModel, load_model
from kneesim_core.phases import PHASE_NAMES
from pydantic import ConfigDict, Field, NonNegativeFloat, PositiveFloat, RootModel, model_validator

from knee_fsm_ic.controller_kinds import Detector
from knee_fsm_ic.impedance import ImpedanceBounds, ImpedanceSet, PhaseImpedance

DEFAULT_CONFIG_PATH = Path(__file__).parent / "config" / "controller.yaml"

Fraction = Annotated[float, Field(ge=0.0, le=1.0)]


class Settings(StrictModel):
    """Base of the controller's settings: strict, and NaN or infinite numbers are refused.

    A NaN threshold would compare false with every signal and silently disable a rule.
    """

    model_config = ConfigDict(allow_inf_nan=False)


class PhaseImpedanceSettings(Settings):
    """Impedance of one phase in the seed's units."""

    stiffness_nm_per_deg: float = Field(ge=0.0, description="K [Nm/deg]")
    equilibrium_deg: float = Field(description="theta_e [deg], knee flexion positive")
    damping_nms_per_deg: float = Field(ge=0.0, description="C [Nms/deg]")

    def to_impedance(self) -> PhaseImpedance:
        return PhaseImpedance(
            self.stiffness_nm_per_deg, self.equilibrium_deg, self.damping_nms_per_deg
        )


class ImpedanceSettings(RootModel[dict[str, PhaseImpedanceSettings]]):
    """The twelve impedance parameters: one block per phase, keyed by the phase's name in
    lower case (``stf``, ``ste``, ``swf``, ``swe``: :data:`kneesim_core.phases.PHASE_NAMES`)."""

    @model_validator(mode="after")
    def _one_block_per_phase(self) -> ImpedanceSettings:
        expected = [name.lower() for name in PHASE_NAMES]
        missing = [k for k in expected if k not in self.root]
        unknown = [k for k in self.root if k not in expected]
        if missing or unknown:
            raise ValueError(f"one block per phase {expected}: missing {missing}, unknown {unknown}")
        return self

    def to_set(self) -> ImpedanceSet:
        return ImpedanceSet(tuple(self.root[name.lower()].to_impedance() for name in PHASE_NAMES))


class BoundsSettings(Settings):
    """Admissible impedance ranges ``[low, high]``, the same for every phase."""

    stiffness_nm_per_deg: tuple[float, float]
    equilibrium_deg: tuple[float, float]
    damping_nms_per_deg: tuple[float, float]

    @model_validator(mode="after")
    def _ordered(self) -> BoundsSettings:
        for name in ("stiffness_nm_per_deg", "equilibrium_deg", "damping_nms_per_deg"):
            low, high = getattr(self, name)
            if not low <= high:
                raise ValueError(f"{name}: low {low} above high {high}")
        if self.stiffness_nm_per_deg[0] < 0 or self.damping_nms_per_deg[0] < 0:
            raise ValueError("stiffness and damping bounds must not be negative")
        return self

    def to_bounds(self) -> ImpedanceBounds:
        return ImpedanceBounds(
            self.stiffness_nm_per_deg, self.equilibrium_deg, self.damping_nms_per_deg
        )


class StepSettings(Settings):
    """Largest change of each impedance parameter per update, the same for every phase."""

    stiffness_nm_per_deg: PositiveFloat = Field(description="dK [Nm/deg]")
    equilibrium_deg: PositiveFloat = Field(description="d theta_e [deg]")
    damping_nms_per_deg: PositiveFloat = Field(description="dC [Nms/deg]")

    def as_array(self) -> np.ndarray:
        """``[dK, d theta_e, dC]``, shape (3,), in the column order of every impedance array."""
        return np.array([self.stiffness_nm_per_deg, self.equilibrium_deg, self.damping_nms_per_deg])


class InitialSpreadSettings(Settings):
    """Where a tuning trial draws its random initial impedance: around the ``impedance`` block.

    K and C are drawn from ``default * (1 -+ relative_spread)``, rounded to the given decimals;
    a damping that is 0 in the default from ``[0, zero_damping_high_nms_per_deg]``; theta_e
    from ``default -+ equilibrium_half_range_deg`` of its phase. Both ends are clipped to the
    impedance bounds. See :func:`ControllerConfig.initial_ranges`.
    """

    relative_spread: float = Field(gt=0.0, lt=1.0, description="K and C: fraction of the default")
    stiffness_decimals: int = Field(ge=0, le=6, description="K rounded to this many decimals [Nm/deg]")
    damping_decimals: int = Field(ge=0, le=6, description="C rounded to this many decimals [Nms/deg]")
    zero_damping_high_nms_per_deg: PositiveFloat
    equilibrium_half_range_deg: dict[str, NonNegativeFloat] = Field(description="per phase, keyed stf..swe")

    @model_validator(mode="after")
    def _one_per_phase(self) -> InitialSpreadSettings:
        expected = [name.lower() for name in PHASE_NAMES]
        if sorted(self.equilibrium_half_range_deg) != sorted(expected):
            raise ValueError(f"equilibrium_half_range_deg: one value per phase {expected}, "
                             f"got {list(self.equilibrium_half_range_deg)}")
        return self


class TimingSettings(Settings):
    """Expected phase durations before the controller has measured any (time evidence)."""

    nominal_stride_s: float = Field(gt=0.3, lt=5.0, description="stride time [s]")
    nominal_phase_fractions: tuple[float, float, float, float] = Field(
        description="STF, STE, SWF, SWE durations as fractions of the stride"
    )
    duration_ema_weight: float = Field(
        gt=0.0, le=1.0, description="weight of the newest phase duration in the running estimate"
    )

    @model_validator(mode="after")
    def _fractions(self) -> TimingSettings:
        fractions = self.nominal_phase_fractions
        if min(fractions) <= 0.0 or abs(sum(fractions) - 1.0) > 0.02:
            raise ValueError(
                f"nominal_phase_fractions must be positive and sum to 1, got {fractions}"
            )
        return self


class ThresholdSettings(Settings):
    """The lab's hard-threshold rules (the baseline detector)."""

    stance_flexion_deg: float = Field(ge=0.0, description="STF->STE: knee flexed more than [deg]")
    swing_flexion_deg: float = Field(ge=0.0, description="SWF->SWE: knee flexed more than [deg]")
    stopped_velocity_deg_s: float = Field(
        description="flexion velocity at or below this counts as stopped [deg/s]"
    )
    loading_fraction_bw: float = Field(
        gt=0.0, lt=2.0, description="SWE->STF when the load exceeds this fraction of body weight"
    )
    unloading_fraction_bw: float = Field(
        gt=0.0,
        lt=2.0,
        description="STE->SWF when the load falls below this fraction of body weight",
    )

    @model_validator(mode="after")
    def _hysteresis(self) -> ThresholdSettings:
        if self.unloading_fraction_bw > self.loading_fraction_bw:
            raise ValueError("unloading_fraction_bw must not exceed loading_fraction_bw")
        return self


Confirm = Annotated[
    float, Field(ge=0.0, lt=0.1, description="Bel(T) must stay above the threshold this long [s]")
]


class RampSettings(Settings):
    """One evidence source: see :func:`knee_fsm_ic.evidence.ramp_mass`.

    ``threshold`` and ``width`` are in the unit the source's key names.
    """

    threshold: float
    width: float = Field(gt=0.0)
    max_belief: Fraction
    max_disbelief: Fraction


class StanceFlexionSources(Settings):
    """STF->STE: the stance flexion peak has passed."""

    confirm_s: Confirm

    flexion_deg: RampSettings = Field(description="knee angle; flexed supports T (precondition)")
    extension_velocity_deg_s: RampSettings = Field(
        description="minus the knee velocity; extending supports T"
    )
    peak_drop_deg: RampSettings = Field(description="drop of the angle below its in-phase maximum")
    unloaded_fraction: RampSettings = Field(
        description="load / stance load; below supports T (stance is over, one-sided)"
    )
    time_fraction: RampSettings = Field(description="time in phase / expected phase duration")


class ToeOffSources(Settings):
    """STE->SWF: toe-off."""

    confirm_s: Confirm

    unloaded_fraction: RampSettings = Field(description="load / stance load; below supports T")
    flexion_rise_deg: RampSettings = Field(
        description="rise of the angle above its in-phase minimum (knee starting to flex)"
    )
    time_fraction: RampSettings = Field(description="time in phase / expected phase duration")


class SwingFlexionSources(Settings):
    """SWF->SWE: the swing flexion peak has passed."""

    confirm_s: Confirm

    flexion_deg: RampSettings = Field(description="knee angle; flexed supports T (precondition)")
    extension_velocity_deg_s: RampSettings = Field(
        description="minus the knee velocity; extending supports T"
    )
    peak_drop_deg: RampSettings = Field(description="drop of the angle below its in-phase maximum")
    loaded_fraction: RampSettings = Field(
        description="load / stance load; above supports T (swing is over, one-sided)"
    )
    time_fraction: RampSettings = Field(description="time in phase / expected phase duration")


class HeelStrikeSources(Settings):
    """SWE->STF: heel strike."""

    confirm_s: Confirm

    loaded_fraction: RampSettings = Field(description="load / stance load; above supports T")
    extension_deg: RampSettings = Field(description="knee angle; extended (below) supports T")
    time_fraction: RampSettings = Field(description="time in phase / expected phase duration")


class DempsterShaferSettings(Settings):
    """Evidence-based detector: sources per transition, combination and firing rule."""

    belief_threshold: float = Field(
        gt=0.5, lt=1.0, description="combined Bel(T) at or above which the transition fires"
    )
    signal_cutoff_hz: float = Field(
        gt=0.5, lt=200.0, description="low-pass cutoff of the detector's angle/velocity [Hz]"
    )
    stance_load_ema_weight: float = Field(
        gt=0.0, le=1.0, description="weight of the newest stance in the stance-load estimate"
    )
    stance_load_range_bw: tuple[float, float] = Field(
        description="clamp of the stance-load estimate, fractions of body weight"
    )
    stance_loaded_fraction: float = Field(
        gt=0.0,
        lt=2.0,
        description="load / stance load from which an STF counts as having carried weight",
    )
    stf_to_ste: StanceFlexionSources
    ste_to_swf: ToeOffSources
    swf_to_swe: SwingFlexionSources
    swe_to_stf: HeelStrikeSources

    @model_validator(mode="after")
    def _range(self) -> DempsterShaferSettings:
        low, high = self.stance_load_range_bw
        if not 0.0 < low <= high:
            raise ValueError(
                f"stance_load_range_bw must satisfy 0 < low <= high, got {low}, {high}"
            )
        return self


class ControllerConfig(Settings):
    """Everything :class:`knee_fsm_ic.controller.FsmImpedanceController` needs."""

    torque_limit_nm: float = Field(gt=0.0, le=200.0, description="torque saturation [Nm]")
    detector: Detector = Field(description="transition detector")
    dwell_s: float = Field(ge=0.0, lt=1.0, description="minimum time in a phase [s]")
    timeout_s: float = Field(gt=0.0, description="longest time in one phase before safe mode [s]")
    hold_rejected_samples: int = Field(
        ge=0, description="consecutive rejected samples during which the last torque is held"
    )
    event_queue_size: int = Field(ge=1, description="events kept until drained (oldest dropped)")
    timing: TimingSettings
    impedance_bounds: BoundsSettings
    max_impedance_step: StepSettings = Field(description="fsm_ic refuses updates that change more")
    impedance: ImpedanceSettings
    initial_impedance_spread: InitialSpreadSettings
    safe_impedance: PhaseImpedanceSettings = Field(description="impedance in safe mode")
    threshold: ThresholdSettings
    dempster_shafer: DempsterShaferSettings

    @model_validator(mode="after")
    def _consistent(self) -> ControllerConfig:
        if self.timeout_s <= self.dwell_s:
            raise ValueError(f"timeout_s {self.timeout_s} must exceed dwell_s {self.dwell_s}")
        bounds = self.impedance_bounds.to_bounds()
        reason = self.impedance.to_set().violation(bounds)
        if reason is not None:
            raise ValueError(f"impedance outside impedance_bounds: {reason}")
        reason = bounds.violation(self.safe_impedance.to_impedance())
        if reason is not None:
            raise ValueError(f"safe_impedance outside impedance_bounds: {reason}")
        return self

    def initial_ranges(self) -> np.ndarray:
        """Low and high ends of a tuning trial's random initial impedance, shape (2, 4, 3).

        Rows per phase (STF..SWE), columns [K Nm/deg, theta_e deg, C Nms/deg]; computed
        from ``impedance``, ``initial_impedance_spread`` and ``impedance_bounds``.
        """
        spread = self.initial_impedance_spread
        default = self.impedance.to_set().as_array()
        bounds = self.impedance_bounds.to_bounds()
        half = np.array([spread.equilibrium_half_range_deg[name.lower()] for name in PHASE_NAMES])
        ranges = np.empty((2, *default.shape))
        for side, sign in enumerate((-1.0, 1.0)):
            factor = 1.0 + sign * spread.relative_spread
            # Python's round, not numpy's: it rounds the decimal value correctly (0.0462 -> 0.046).
            stiffness = [round(k * factor, spread.stiffness_decimals)
                         for k in default[:, 0]]
            damping = [round(d * factor, spread.damping_decimals) if d != 0
                       else (0.0 if sign < 0 else spread.zero_damping_high_nms_per_deg)
                       for d in default[:, 2]]
            ranges[side] = np.column_stack([stiffness, default[:, 1] + sign * half, damping])
            ranges[side] = [bounds.clip(PhaseImpedance(*map(float, row))).as_array() for row in ranges[side]]
        return ranges


def load_controller_config(path: str | Path | None = None) -> ControllerConfig:
    """Read and validate a controller configuration.

    Parameters
    ----------
    path : str or Path, optional
        YAML file; the packaged ``config/controller.yaml`` if omitted.

    Raises
    ------
    kneesim_core.config.ConfigError
        If the file cannot be read or a field is missing, unknown, of the wrong
        type or out of range; the message names the file and the field.
    """
    return load_model(ControllerConfig, DEFAULT_CONFIG_PATH if path is None else path)
