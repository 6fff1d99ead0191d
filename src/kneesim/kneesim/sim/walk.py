"""A walking session: the plant closed with a knee controller, recorded per sample and per stride.

This is the in-process fast path: the same plant and controller objects that the
ROS nodes wrap, stepped by :mod:`kneesim.sim.closed_loop` at full speed. The controller is the FSM
impedance controller with the Dempster-Shafer (``"ds"``) or hard-threshold
(``"threshold"``) detector, or the ground-truth-phase reference controller
(``"reference"``), which takes its phases from the simulator and so separates
detector problems from plant or impedance problems.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from gait_sim.person import ReactiveGains
from gait_sim.plant import SOLVER_ITERATIONS, Plant
from gait_sim.reflex import ReflexGains
from knee_fsm_ic.controller import FaultEvent, FsmImpedanceController, GaitEvent
from knee_fsm_ic.factory import CONTROLLERS, PUBLISHED_IMPEDANCE, REFERENCE_IMPEDANCE
from knee_fsm_ic.features import StrideFeatures, Targets, normative_knee_curve
from knee_fsm_ic.impedance import ImpedanceSet, Phase
from kneesim_core.phases import N_PHASES
from kneesim_core.sample import GroundTruth, SensorSample

from kneesim.plots import pyplot, save_figure
from kneesim.sim import closed_loop


@dataclass
class WalkLog:
    """Per-sample record [SI units], detected events and per-stride features of a session.

    ``events`` holds the FSM's phase transitions (empty for the reference
    controller, whose phases are the truth's); ``phase`` per sample is the
    controller's phase in force either way.
    """

    detector: str = "ds"
    t: list[float] = field(default_factory=list)
    knee_angle: list[float] = field(default_factory=list)  # rad, sensor
    pylon_load: list[float] = field(default_factory=list)  # N, sensor
    torque: list[float] = field(default_factory=list)  # Nm, command
    grf_prosthetic: list[float] = field(default_factory=list)  # N, vertical, ground truth
    grf_sound: list[float] = field(default_factory=list)  # N, vertical, ground truth
    phase: list[int] = field(default_factory=list)  # controller phase, -1 if none
    tether_force: list[float] = field(default_factory=list)  # N, forward on the pelvis (reactive person)
    heel_strikes: list[float] = field(default_factory=list)  # s, ground truth
    toe_offs: list[float] = field(default_factory=list)  # s, ground truth
    events: list[GaitEvent] = field(default_factory=list)  # detected transitions
    faults: list[FaultEvent] = field(default_factory=list)  # FSM timeouts, sensor faults
    strides: list[StrideFeatures] = field(default_factory=list)
    fell_at: float | None = None
    fall_reason: str | None = None  # the plant's (gait_sim.plant.Plant.fall_reason), with fell_at

    def arrays(self) -> dict[str, np.ndarray]:
        return {name: np.asarray(getattr(self, name))
                for name in ("t", "knee_angle", "pylon_load", "torque", "phase", "grf_prosthetic", "grf_sound")}

    def detected(self, phase: Phase) -> np.ndarray:
        """Times [s] of the detected transitions into ``phase``: STF heel strike, SWF toe-off.

        A restart in STF from safe mode counts as a heel strike.
        """
        return np.array([e.t for e in self.events if e.to_phase is phase])


def walk(
    subject: str = "AB1",
    task: str = "treadmill",
    seconds: float = 60.0,
    seed: int = 0,
    impedance: ImpedanceSet | None = None,
    progress: Callable[[float], None] | None = None,
    detector: str = "ds",
    solver_iterations: int = SOLVER_ITERATIONS,
    person: str = "scripted",
    on_step: Callable[[Plant], None] | None = None,
    reactive_gains: ReactiveGains | None = None,
    reflex_gains: ReflexGains | None = None,
) -> tuple[Plant, WalkLog]:
    """Walk ``subject`` on ``task`` for ``seconds`` with the controller ``detector`` names.

    Parameters
    ----------
    subject, task : str
        Shipped subject (or subject YAML) and task names.
    seconds : float
        Simulated time [s]; the session stops early, recording the time, if the person falls.
    seed : int
        Seed of the plant's variability and noise.
    impedance : ImpedanceSet, optional
        Impedance for the whole session; by default :data:`~knee_fsm_ic.factory.REFERENCE_IMPEDANCE` for the
        reference and the controller configuration's for the FSM.
    progress : callable, optional
        Called with the simulated time [s] once per simulated second.
    detector : str
        ``"ds"`` (the default) or ``"threshold"`` (FSM controller with that detector), or
        ``"reference"`` (ground-truth phases, which plant validation uses so that it does
        not depend on a detector).
    solver_iterations : int
        Iterations of Bullet's contact solver per step (:class:`~gait_sim.plant.Plant`).
    person : str
        ``"scripted"``, ``"reactive"`` or ``"reflex"`` (:class:`~gait_sim.plant.Plant`). The
        physics-driven persons (reactive, reflex) walk with
        :data:`~knee_fsm_ic.factory.PUBLISHED_IMPEDANCE` unless ``impedance`` is given.
    on_step : callable, optional
        Called with the plant after every step (for measurements the log does not keep).
    reactive_gains : ReactiveGains, optional
        The reactive person's gains (default: the plant's; the other persons ignore them).
    reflex_gains : ReflexGains, optional
        The reflex person's gains (default: the plant's; the other persons ignore them).

    Returns
    -------
    plant : Plant
        The (closed) plant, for its subject, task and body weight.
    log : WalkLog
        The record of the session.

    Raises
    ------
    ValueError
        If ``detector`` is unknown or ``impedance`` is outside the configured bounds.
    """
    if detector not in CONTROLLERS:  # before a plant is built for nothing
        raise ValueError(f"detector must be one of {', '.join(CONTROLLERS)}, got {detector!r}")
    if person != "scripted" and impedance is None:
        impedance = ImpedanceSet.from_array(PUBLISHED_IMPEDANCE)
    if detector == "reference":
        impedance = impedance or ImpedanceSet.from_array(REFERENCE_IMPEDANCE)
    plant, controller = closed_loop.start(subject, task, seed=seed, controller=detector, impedance=impedance,
                                          person=person, reactive_gains=reactive_gains,
                                          reflex_gains=reflex_gains, solver_iterations=solver_iterations)
    fsm = controller if isinstance(controller, FsmImpedanceController) else None  # its events are logged
    log = WalkLog(detector)

    def record(sample: SensorSample, truth: GroundTruth, torque: float) -> None:
        if fsm is not None:
            log.events.extend(fsm.drain_events())
            log.faults.extend(fsm.drain_faults())
        phase = controller.phase
        log.t.append(sample.t)
        log.knee_angle.append(sample.knee_angle)
        log.pylon_load.append(sample.pylon_load)
        log.torque.append(torque)
        log.grf_prosthetic.append(truth.vertical_grf)
        log.grf_sound.append(truth.sound_vertical_grf)
        log.phase.append(-1 if phase is None else int(phase))
        log.tether_force.append(plant.tether_force)
        if on_step is not None:
            on_step(plant)
        if truth.heel_strike:
            log.heel_strikes.append(truth.t)
        if truth.toe_off:
            log.toe_offs.append(truth.t)
        if progress is not None and len(log.t) % 1000 == 1:
            progress(sample.t)

    def keep(stride: StrideFeatures) -> bool:
        log.strides.append(stride)
        return False

    try:
        log.fell_at = closed_loop.run(plant, controller, seconds, record, keep)
    finally:
        plant.close()
    if log.fell_at is not None:
        log.fall_reason = plant.fall_reason
    return plant, log


@dataclass(frozen=True)
class EventMatch:
    """Detected events paired one to one with true events.

    Attributes
    ----------
    errors_s : ndarray, shape (n_matched,)
        Detected minus true time of each pair [s].
    missed : int
        True events without a detection within the tolerance.
    extra : int
        Detections without a true event within the tolerance.
    """

    errors_s: np.ndarray
    missed: int
    extra: int

    @property
    def median_abs_error_s(self) -> float:
        """Median absolute timing error [s]; NaN if nothing matched."""
        return float(np.median(np.abs(self.errors_s))) if self.errors_s.size else math.nan


MATCH_TOLERANCE_S = 0.15


def match_events(true_s: Sequence[float], detected_s: Sequence[float],
                 tolerance_s: float = MATCH_TOLERANCE_S) -> EventMatch:
    """Pair each detection with the nearest unused true event within ``tolerance_s`` [s].

    Both sequences are times in ascending order. A detection farther than the
    tolerance from every unused true event is extra; a true event left unpaired
    is missed. The default tolerance (150 ms) is about a tenth of a stride.
    """
    truth = np.asarray(true_s, dtype=float)
    used = np.zeros(truth.size, dtype=bool)
    errors, extra = [], 0
    for d in detected_s:
        i = int(np.searchsorted(truth, d))
        candidates = [j for j in (i - 1, i) if 0 <= j < truth.size and not used[j]]
        j = min(candidates, key=lambda j: abs(d - truth[j]), default=None)
        if j is None or abs(d - truth[j]) > tolerance_s:
            extra += 1
        else:
            used[j] = True
            errors.append(d - truth[j])
    return EventMatch(np.array(errors), int((~used).sum()), extra)


def detection_report(log: WalkLog) -> dict[str, EventMatch]:
    """Detected heel strikes (entries to STF) and toe-offs (entries to SWF) against the truth.

    The FSM starts in the phase its first sample gives, so the true heel strikes up to its
    first transition (a landing in an STF it started in) are left out, and so is a last true event
    too close to the end of the log for its detection to have come yet.
    """
    first = log.events[0].t if log.events else math.inf
    end = log.t[-1] if log.t else 0.0
    pairs = {"heel strike": ([t for t in log.heel_strikes if t > first], log.detected(Phase.STF)),
             "toe-off": (list(log.toe_offs), log.detected(Phase.SWF))}
    report = {}
    for name, (truth, detected) in pairs.items():
        if truth and truth[-1] > end - MATCH_TOLERANCE_S and not np.any(detected >= truth[-1]):
            truth = truth[:-1]
        report[name] = match_events(truth, detected)
    return report


def stride_table(log: WalkLog, body_weight: float) -> list[dict[str, float]]:
    """One row per completed stride: duration [s], feature angles [deg], loading peak [BW],
    and stance fraction (the ground-truth toe-off's time in the stride / its duration; NaN
    without exactly one toe-off in it)."""
    t = np.asarray(log.t)
    load = np.asarray(log.pylon_load)
    toe_offs = np.asarray(log.toe_offs)
    rows = []
    for i, stride in enumerate(log.strides):
        end = stride.t_start + stride.duration_s
        in_stride = (t >= stride.t_start) & (t < end)
        toe_off = toe_offs[(toe_offs >= stride.t_start) & (toe_offs < end)]
        stance = (toe_off[0] - stride.t_start) / stride.duration_s if toe_off.size == 1 else math.nan
        rows.append({
            "stride": i + 1,
            "start_s": stride.t_start,
            "duration_s": stride.duration_s,
            **{f"P_{phase.name}_deg": stride.peak_angle_deg[phase] for phase in Phase},
            "load_peak_bw": float(load[in_stride].max() / body_weight),
            "stance_fraction": float(stance),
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


def phase_boundaries(log: WalkLog) -> np.ndarray:
    """Where each stride entered each phase after its first (STE, SWF, SWE), % of its gait cycle:
    shape (strides, N_PHASES - 1).

    From the controller's phase per sample; NaN where a stride has no entry to the phase.
    """
    t = np.asarray(log.t)
    phase = np.asarray(log.phase)
    change = np.flatnonzero(np.diff(phase) != 0) + 1
    entry_t, entry_phase = t[change], phase[change]
    rows = np.full((len(log.strides), N_PHASES - 1), np.nan)
    for i, stride in enumerate(log.strides):
        inside = (entry_t > stride.t_start) & (entry_t < stride.t_start + stride.duration_s)
        for column, p in enumerate(tuple(Phase)[1:]):  # every phase a stride enters after its start
            times = entry_t[inside & (entry_phase == p)]
            if times.size:
                rows[i, column] = 100.0 * (times[0] - stride.t_start) / stride.duration_s
    return rows


def true_toe_off_percent(log: WalkLog) -> np.ndarray:
    """The true toe-off of each stride, % of its (detected) gait cycle; NaN if none."""
    toe_offs = np.asarray(log.toe_offs)
    out = np.full(len(log.strides), np.nan)
    for i, stride in enumerate(log.strides):
        inside = toe_offs[(toe_offs > stride.t_start) & (toe_offs < stride.t_start + stride.duration_s)]
        if inside.size:
            out[i] = 100.0 * (inside[0] - stride.t_start) / stride.duration_s
    return out


_PHASE_COLOURS = tuple(f"C{int(phase)}" for phase in Phase)  # matplotlib's colour cycle, in phase order


def plot_walk(log: WalkLog, targets: Targets, path: Path, title: str,
              trace_seconds: float = 5.0) -> Path:
    """Knee angle over the gait cycle with the detected phase boundaries, and a time trace.

    Top: knee angle against % gait cycle (mean +- SD over strides), Winter's normative
    curve, the target points, the mean entry of STE, SWF and SWE as detected (solid) and
    the true toe-off (dashed). Bottom: the last ``trace_seconds`` of the session, knee
    angle and pylon load against time on the controller's phases (shaded), with the true
    heel strikes and toe-offs marked.
    """
    plt = pyplot()
    profiles = gait_cycle_profiles(log)
    percent = np.linspace(0, 100, profiles.shape[1])
    fig, (ax, trace) = plt.subplots(2, 1, figsize=(7.0, 7.5))
    if len(profiles):
        mean, sd = profiles.mean(axis=0), profiles.std(axis=0)
        ax.fill_between(percent, mean - sd, mean + sd, alpha=0.3, label="prosthetic knee, +-SD")
        ax.plot(percent, mean, lw=2, label=f"mean of {len(profiles)} strides")
        boundaries = np.nanmean(phase_boundaries(log), axis=0) if len(log.strides) else []
        for p, x in zip(tuple(Phase)[1:], boundaries, strict=False):
            if math.isfinite(x):
                ax.axvline(x, color=_PHASE_COLOURS[p], lw=1.2, label=f"{p.name} entry ({log.detector})")
        toe_off = true_toe_off_percent(log)
        if np.isfinite(toe_off).any():
            ax.axvline(float(np.nanmean(toe_off)), color="k", ls=":", lw=1.2, label="toe-off (truth)")
    normative = normative_knee_curve()
    ax.plot(percent, normative(percent), "k--", lw=1, label="Winter normative")
    ax.plot(100 * np.cumsum(targets.duration_fraction), targets.peak_angle_deg, "r*", ms=12,
            label="targets")
    ax.set_xlabel("Gait cycle (%)")
    ax.set_ylabel("Knee angle (deg)")
    ax.set_title(title)
    ax.legend(fontsize=7, ncol=2)

    t = np.asarray(log.t)
    if t.size:
        shown = t >= t[-1] - trace_seconds
        ts, phase = t[shown], np.asarray(log.phase)[shown]
        change = np.r_[0, np.flatnonzero(np.diff(phase) != 0) + 1, phase.size]
        for a, b in zip(change[:-1], change[1:], strict=True):
            if phase[a] >= 0:
                trace.axvspan(ts[a], ts[b - 1], color=_PHASE_COLOURS[phase[a]], alpha=0.15, lw=0)
        trace.plot(ts, np.degrees(np.asarray(log.knee_angle)[shown]), "k", lw=1.2)
        load_axis = trace.twinx()
        load_axis.plot(ts, np.asarray(log.pylon_load)[shown], color="tab:red", lw=0.8)
        load_axis.set_ylabel("Pylon load (N)", color="tab:red")
        for times, marker, name in ((log.heel_strikes, "v", "heel strike"),
                                    (log.toe_offs, "^", "toe-off")):
            inside = [x for x in times if x >= ts[0]]
            trace.plot(inside, np.zeros(len(inside)), marker, color="k", ls="none", ms=6,
                       label=f"{name} (truth)")
        handles = [plt.Rectangle((0, 0), 1, 1, color=_PHASE_COLOURS[p], alpha=0.3, label=p.name)
                   for p in Phase]
        trace.legend(handles=handles + trace.get_legend_handles_labels()[0], fontsize=7, ncol=3,
                     loc="upper left")
    trace.set_xlabel("Time (s)")
    trace.set_ylabel("Knee angle (deg)")
    trace.set_title(f"Last {trace_seconds:g} s: {log.detector} phases (shaded)")
    return save_figure(fig, path)


def plot_features(log: WalkLog, targets: Targets, path: Path, title: str) -> Path:
    """Per-stride features P (top row, deg) and D (bottom row, fraction) against the targets.

    Valid strides are dots, invalid ones crosses at the values they have; the targets of
    ``targets`` are red lines.
    """
    plt = pyplot()
    number = np.arange(1, len(log.strides) + 1)
    P = np.array([s.peak_angle_deg for s in log.strides]).reshape(-1, N_PHASES)
    D = np.array([s.duration_fraction for s in log.strides]).reshape(-1, N_PHASES)
    valid = np.array([s.valid for s in log.strides], dtype=bool)
    fig, axes = plt.subplots(2, N_PHASES, figsize=(12.0, 5.5), sharex=True)
    for row, (values, target, unit) in enumerate(
        ((P, targets.peak_angle_deg, "P (deg)"), (D, targets.duration_fraction, "D (fraction)"))
    ):
        for p in Phase:
            ax = axes[row, p]
            ax.plot(number[valid], values[valid, p], "o", ms=3, color=_PHASE_COLOURS[p])
            ax.plot(number[~valid], values[~valid, p], "x", ms=4, color="0.5")
            ax.axhline(target[p], color="r", lw=1.2)
            ax.set_title(f"{p.name}: {unit[0]}_{p + 1}", fontsize=9)
            if p is Phase.STF:
                ax.set_ylabel(unit)
            if row == 1:
                ax.set_xlabel("Stride")
    fig.suptitle(f"{title} ({int(valid.sum())} valid of {len(valid)} strides; red: target)")
    return save_figure(fig, path)
