"""Validated configuration of the PICE impedance tuner (``config/tuner*.yaml``).

Two packaged presets (:data:`PRESETS`): ``seed``, the seed's method with its
stated parameters (``config/tuner.yaml``, the default), and ``calibrated``, the
project's changes (``config/tuner-calibrated.yaml``), each deviation justified
in that file by a measurement. Every number of the tuner lives in the YAML file and is checked here; unknown
keys and out-of-range values are refused with a
:class:`kneesim_core.config.ConfigError` that names the file and the field. Which
values the seed printed, which come from the lab's code and which are inferred
is said next to each value in the YAML file (and in pice-parameters.md).
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
from kneesim_core.config import ConfigError, StrictModel, load_model
from pydantic import Field, PositiveFloat, PositiveInt, model_validator

from pice_tuner.pice import OnlineConfig, PiceConfig
from pice_tuner.presets import DEFAULT_PRESET, PRESETS

DEFAULT_CONFIG_PATH = PRESETS[DEFAULT_PRESET]


class PiceSettings(StrictModel):
    """Policy iteration (both offline and online); see :class:`pice_tuner.pice.PiceConfig`."""

    alpha: float = Field(gt=0.0, lt=1.0, description="discount factor")
    delta: PositiveFloat = Field(description="radius of the Frobenius ball of H")
    r_s_diag: tuple[float, float] = Field(description="diagonal of R_s on scaled states")
    r_a_diag: tuple[float, float, float] = Field(description="diagonal of R_a on normalised actions")
    eps_a: PositiveFloat = Field(description="offline tolerance on ||r_i - r_(i-1)||")
    max_offline_iterations: PositiveInt
    evaluation: Literal["exact", "paper"] = "exact"
    cycle_rule: Literal["none", "best"] = Field(
        default="best", description="stop a policy-iteration cycle at its cheapest member")
    cycle_tol: float = Field(default=0.0, ge=0.0, description="near-repeat tolerance of a cycle")
    cycle_estimate: Literal["q", "model"] = Field(
        default="q", description="cost estimate that picks a cycle's member")
    cost_floor: bool = Field(default=False, description="evaluate over H - blkdiag(R_s, R_a) PSD")
    acceleration: Literal["none", "secant"] = Field(
        default="none", description="offline step: plain, or a safeguarded secant extrapolation")
    final_check: Literal["none", "model"] = Field(
        default="none", description="return the last policy, or the evaluated one cheapest on a fitted model")
    saturated_weight: float = Field(
        default=1.0, ge=0.0, le=1.0,
        description="evaluation weight of the samples whose next action the box clips (1: all alike, 0: drop)")

    @model_validator(mode="after")
    def _psd(self) -> PiceSettings:
        if min(self.r_s_diag) < 0.0 or min(self.r_a_diag) < 0.0:
            raise ValueError("r_s_diag and r_a_diag must not be negative (R_s, R_a PSD)")
        return self


class OnlineSettings(StrictModel):
    """Online PICE (Algorithm 2); see :class:`pice_tuner.pice.OnlineConfig`."""

    batch_size: int = Field(ge=3, description="N_b, new samples per policy update")
    eps_b: PositiveFloat = Field(description="early stop on the batch mean stage cost")
    confidence: float = Field(gt=0.0, lt=1.0, description="level of the slope interval")
    exploration_sd: float = Field(ge=0.0, description="SD of the exploration noise")
    evaluation_data: Literal["batch", "all"] = Field(
        description="evaluate on the last batch only (the seed) or on all data so far")
    reactivation_threshold: PositiveFloat | None = Field(
        description="mean cost that resumes learning (null: never)")
    reactivate_off_target: bool = Field(description="also resume when the phase stays off target")
    reactivation_window: PositiveInt = Field(description="updates the off-target rule looks at")
    reactivation_required: PositiveInt = Field(description="of which this many must be on target")
    update_check: Literal["none", "model"] = Field(
        default="none", description="put an update in force only where the fitted model rates it no worse")
    refused_update: Literal["keep", "retrain"] = Field(
        default="keep", description="after a refused update keep the policy in force, or retrain offline "
                                    "on the same data and put that in force where the model rates it no worse")

    @model_validator(mode="after")
    def _window(self) -> OnlineSettings:
        if self.reactivation_required > self.reactivation_window:
            raise ValueError("reactivation_required must not exceed reactivation_window")
        return self


class ScalingSettings(StrictModel):
    """State and action scaling between physical and normalised units."""

    peak_error_deg: PositiveFloat = Field(description="peak error of scaled state 1 [deg]")
    duration_error_fraction: PositiveFloat = Field(
        description="duration error of scaled state 1 [fraction of the gait cycle]"
    )
    action_step: tuple[
        tuple[PositiveFloat, PositiveFloat, PositiveFloat],
        tuple[PositiveFloat, PositiveFloat, PositiveFloat],
        tuple[PositiveFloat, PositiveFloat, PositiveFloat],
        tuple[PositiveFloat, PositiveFloat, PositiveFloat],
    ] = Field(description="per phase [dK Nm/deg, d theta_e deg, dC Nms/deg] of a unit action")


class LoopSettings(StrictModel):
    """The impedance-update loop: cadence, target set, safety range, success, cap."""

    window_strides: PositiveInt = Field(description="gait cycles per impedance update")
    settle_strides: int = Field(ge=0, description="strides skipped after each update")
    min_valid_strides: PositiveInt = Field(description="valid strides a window needs")
    tolerance_peak_deg: PositiveFloat
    tolerance_duration_fraction: PositiveFloat
    safety_peak_error_deg: PositiveFloat
    success_window: PositiveInt
    success_required: PositiveInt
    latch_phase_success: bool
    max_updates: PositiveInt

    @model_validator(mode="after")
    def _consistent(self) -> LoopSettings:
        if self.min_valid_strides > self.window_strides:
            raise ValueError("min_valid_strides must not exceed window_strides")
        if self.success_required > self.success_window:
            raise ValueError("success_required must not exceed success_window")
        if self.safety_peak_error_deg <= self.tolerance_peak_deg:
            raise ValueError("safety_peak_error_deg must exceed tolerance_peak_deg")
        return self


class TunerConfig(StrictModel):
    """Everything the impedance-update loop and the policy bank need."""

    pice: PiceSettings
    online: OnlineSettings
    scaling: ScalingSettings
    loop: LoopSettings

    def pice_config(self) -> PiceConfig:
        """The core's :class:`PiceConfig` (box U = [-1, 1]^3 on normalised actions)."""
        p = self.pice
        return PiceConfig(
            alpha=p.alpha, delta=p.delta, r_s_diag=p.r_s_diag, r_a_diag=p.r_a_diag,
            eps_a=p.eps_a, max_offline_iterations=p.max_offline_iterations,
            evaluation=p.evaluation, cycle_rule=p.cycle_rule, cycle_tol=p.cycle_tol,
            cycle_estimate=p.cycle_estimate, cost_floor=p.cost_floor, acceleration=p.acceleration,
            final_check=p.final_check, saturated_weight=p.saturated_weight,
        )

    def online_config(self) -> OnlineConfig:
        """The core's :class:`OnlineConfig`; its target box is the loop's target set, scaled."""
        o, loop = self.online, self.loop
        box = (loop.tolerance_peak_deg / self.scaling.peak_error_deg,
               loop.tolerance_duration_fraction / self.scaling.duration_error_fraction)
        return OnlineConfig(
            batch_size=o.batch_size, eps_b=o.eps_b, confidence=o.confidence,
            exploration_sd=o.exploration_sd, evaluation_data=o.evaluation_data,
            reactivation_threshold=o.reactivation_threshold,
            target_box=box if o.reactivate_off_target else None,
            reactivation_window=o.reactivation_window, reactivation_required=o.reactivation_required,
            update_check=o.update_check, refused_update=o.refused_update,
        )

    @property
    def state_scale(self) -> np.ndarray:
        """Divisors [deg, fraction] from errors to scaled states, shape (2,)."""
        return np.array([self.scaling.peak_error_deg, self.scaling.duration_error_fraction])

    @property
    def action_step(self) -> np.ndarray:
        """Physical increment of a unit action per phase, shape (4, 3) [K, theta_e, C]."""
        return np.array(self.scaling.action_step, dtype=float)


def load_tuner_config(path: str | Path | None = None, preset: str | None = None) -> TunerConfig:
    """Load and validate a tuner configuration: a file, or a packaged preset (default ``seed``).

    Parameters
    ----------
    path : str or Path, optional
        A tuner YAML file; excludes ``preset``.
    preset : str, optional
        A name of :data:`PRESETS`.

    Raises
    ------
    kneesim_core.config.ConfigError
        If the file is missing, not YAML or invalid (the message names the
        field), if the preset is unknown, or if both a path and a preset are given.
    """
    if path is not None and preset:
        raise ConfigError(f"give a tuner config file or a preset, not both ({path}, {preset!r})")
    if path is None:
        name = preset or DEFAULT_PRESET
        if name not in PRESETS:
            raise ConfigError(f"unknown tuner preset {name!r}; known: {', '.join(PRESETS)}")
        path = PRESETS[name]
    return load_model(TunerConfig, path)
