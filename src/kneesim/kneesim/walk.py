"""A walking session: the plant closed with a knee controller, recorded per sample and per stride.

This is the in-process fast path: the same plant and controller objects that the
ROS nodes wrap, stepped in one loop at full speed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from gait_sim.plant import Plant
from gait_sim.subject import load_subject, load_task
from knee_fsm_ic.features import StrideFeatures, StrideFeatureTracker
from knee_fsm_ic.impedance import ImpedanceSet
from knee_fsm_ic.reference import GroundTruthPhaseController
from knee_fsm_ic.settings import load_controller_config

# Default impedance of the walking plant, found by hand against it (issue 2):
# K [Nm/deg], theta_e [deg], C [Nms/deg] for STF, STE, SWF, SWE.
DEFAULT_IMPEDANCE = np.array(
    [[4.5, 5.0, 0.05], [1.0, 10.0, 0.03], [0.15, 50.0, 0.004], [0.3, 5.0, 0.012]]
)


@dataclass
class WalkLog:
    """Per-sample record [SI units] and per-stride features of a session."""

    t: list[float] = field(default_factory=list)
    knee_angle: list[float] = field(default_factory=list)  # rad, sensor
    pylon_load: list[float] = field(default_factory=list)  # N, sensor
    torque: list[float] = field(default_factory=list)  # Nm, command
    phase: list[int] = field(default_factory=list)  # controller phase, -1 if none
    heel_strikes: list[float] = field(default_factory=list)  # s, ground truth
    toe_offs: list[float] = field(default_factory=list)  # s, ground truth
    strides: list[StrideFeatures] = field(default_factory=list)
    fell_at: float | None = None

    def arrays(self) -> dict[str, np.ndarray]:
        return {name: np.asarray(getattr(self, name))
                for name in ("t", "knee_angle", "pylon_load", "torque", "phase")}


def walk(
    subject: str = "AB1",
    task: str = "treadmill",
    seconds: float = 60.0,
    seed: int = 0,
    impedance: ImpedanceSet | None = None,
    progress: Callable[[float], None] | None = None,
) -> tuple[Plant, WalkLog]:
    """Walk ``subject`` on ``task`` for ``seconds`` with the ground-truth-phase controller.

    Returns the plant (for its subject, task and body weight) and the log. The
    session stops early, recording the time, if the person falls.
    """
    plant = Plant(load_subject(subject), load_task(task), seed=seed)
    config = load_controller_config()
    controller = GroundTruthPhaseController(
        impedance or ImpedanceSet.from_array(DEFAULT_IMPEDANCE),
        config.impedance_bounds.to_bounds(), config.torque_limit_nm,
        config.hold_rejected_samples,
    )
    tracker = StrideFeatureTracker()
    log = WalkLog()
    torque = 0.0
    steps = int(round(seconds / plant.dt))
    for k in range(steps):
        sample = plant.step(torque)
        truth = plant.truth
        torque = controller.step(sample, truth)
        phase = controller.phase
        log.t.append(sample.t)
        log.knee_angle.append(sample.knee_angle)
        log.pylon_load.append(sample.pylon_load)
        log.torque.append(torque)
        log.phase.append(-1 if phase is None else int(phase))
        if truth.heel_strike:
            log.heel_strikes.append(truth.t)
        if truth.toe_off:
            log.toe_offs.append(truth.t)
        stride = tracker.update(sample.t, math.degrees(sample.knee_angle), phase)
        if stride is not None:
            log.strides.append(stride)
        if truth.fallen:
            log.fell_at = truth.t
            break
        if progress is not None and k % 1000 == 0:
            progress(sample.t)
    plant.close()
    return plant, log


def stride_table(log: WalkLog, body_weight: float) -> list[dict[str, float]]:
    """One row per completed stride: duration [s], feature angles [deg], loading peak [BW]."""
    t = np.asarray(log.t)
    load = np.asarray(log.pylon_load)
    rows = []
    for i, stride in enumerate(log.strides):
        in_stride = (t >= stride.t_start) & (t < stride.t_start + stride.duration_s)
        rows.append({
            "stride": i + 1,
            "start_s": stride.t_start,
            "duration_s": stride.duration_s,
            "P_STF_deg": stride.peak_angle_deg[0],
            "P_STE_deg": stride.peak_angle_deg[1],
            "P_SWF_deg": stride.peak_angle_deg[2],
            "P_SWE_deg": stride.peak_angle_deg[3],
            "load_peak_bw": float(load[in_stride].max() / body_weight),
            "valid": stride.valid,
        })
    return rows


def gait_cycle_profiles(log: WalkLog, points: int = 101) -> np.ndarray:
    """Knee angle [deg] of each stride resampled on 0..100 % of the gait cycle: (strides, points)."""
    t = np.asarray(log.t)
    angle = np.degrees(np.asarray(log.knee_angle))
    profiles = []
    for stride in log.strides:
        grid = stride.t_start + np.linspace(0.0, stride.duration_s, points)
        profiles.append(np.interp(grid, t, angle))
    return np.array(profiles).reshape(-1, points)


def plot_walk(log: WalkLog, targets_deg: np.ndarray, targets_fraction: np.ndarray,
              path: Path, title: str) -> Path:
    """Knee angle against % gait cycle (mean +- SD), the normative curve and target points."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from knee_fsm_ic.features import normative_knee_curve

    profiles = gait_cycle_profiles(log)
    percent = np.linspace(0, 100, profiles.shape[1])
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    if len(profiles):
        mean, sd = profiles.mean(axis=0), profiles.std(axis=0)
        ax.fill_between(percent, mean - sd, mean + sd, alpha=0.3, label="prosthetic knee, +-SD")
        ax.plot(percent, mean, lw=2, label=f"mean of {len(profiles)} strides")
    normative = normative_knee_curve()
    ax.plot(percent, normative(percent), "k--", lw=1, label="Winter normative")
    ax.plot(100 * np.cumsum(targets_fraction), targets_deg, "r*", ms=12, label="targets")
    ax.set_xlabel("Gait cycle (%)")
    ax.set_ylabel("Knee angle (deg)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
