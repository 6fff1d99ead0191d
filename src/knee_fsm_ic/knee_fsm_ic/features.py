"""Per-gait-cycle knee features (the PICE state) and their targets.

A gait cycle runs from a heel strike of the prosthetic foot to the next. In
each FSM phase the feature point is the local extremum of the knee angle in
that phase: STF maximum (stance flexion peak), STE minimum, SWF maximum
(swing flexion peak), SWE minimum. ``P_i`` is the extremal angle [deg];
``D_i`` is the interval from the previous feature point (from heel strike for
``D_1``) to this one as a fraction of the gait cycle (Li et al. 2022, the
lab's code). On Winter's normative curve this gives P = [16.3, 5.2, 66.6,
-3.0] deg and D = [0.14, 0.25, 0.32, 0.26].

The feature point's time is the first sample within ``plateau_tolerance_deg``
of the extremum, not the extremal sample itself. A knee resting on its
extension stop has a flat minimum; the extremal sample of a flat stretch is
wherever the sensor noise puts its lowest value, so its time jumps across the
whole plateau from one cycle to the next (measured on the plant, AB1 treadmill,
the STE minimum at 0.49 +- 0.07 of the cycle), while the knee reaching the
stop is a repeatable event (0.42 +- 0.02 with 0.2 deg). The default, four
potentiometer noise SDs (at two the first arrival on a flat stretch can still
wait tens of samples for a low enough noise value), moves the feature points of
Winter's smooth curve by at most 0.012 of the cycle, earlier; 0 gives the
extremal sample (the first of equal values).

A cycle whose phases are missing, out of order or unlabelled (safe mode), or
whose duration is implausible, is marked invalid with a reason and is never
averaged in. Angles here are in degrees, like the impedance.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
from kneesim_core.config import ConfigError, StrictModel, load_model
from kneesim_core.phases import N_PHASES
from pydantic import Field, model_validator
from scipy.interpolate import CubicSpline

from knee_fsm_ic.impedance import Phase

DEFAULT_TARGETS_PATH = Path(__file__).parent / "config" / "targets.yaml"
DEFAULT_MIN_CYCLE_S = 0.4  # faster than any walking stride
DEFAULT_MAX_CYCLE_S = 4.0  # slower than the slowest treadmill walking (~1.5 s strides)
DEFAULT_PLATEAU_TOLERANCE_DEG = 0.2  # 4 SDs of the plant's potentiometer noise (module docstring)

_PHASE_ORDER = (Phase.STF, Phase.STE, Phase.SWF, Phase.SWE)
_IS_MAXIMUM = (True, False, True, False)  # STF max, STE min, SWF max, SWE min


@dataclass(frozen=True, slots=True)
class StrideFeatures:
    """Features of one gait cycle.

    Attributes
    ----------
    t_start : float
        Heel strike that opens the cycle [s].
    duration_s : float
        Cycle duration, heel strike to next heel strike [s].
    peak_angle_deg : tuple of 4 float
        P: knee angle at the feature point of STF, STE, SWF, SWE [deg]
        (NaN where a phase is missing).
    peak_time_s : tuple of 4 float
        Time of each feature point [s]: the first sample within the plateau
        tolerance of the extremum (NaN where a phase is missing).
    duration_fraction : tuple of 4 float
        D: interval from the previous feature point (heel strike for D_1) as a
        fraction of the cycle.
    valid : bool
        False if the cycle must not be used; see ``reason``.
    reason : str or None
        Why the cycle is invalid, None if valid.
    """

    t_start: float
    duration_s: float
    peak_angle_deg: tuple[float, float, float, float]
    peak_time_s: tuple[float, float, float, float]
    duration_fraction: tuple[float, float, float, float]
    valid: bool
    reason: str | None

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """``(P, D)``: angle features [deg] and duration features [fraction], each shape (4,)."""
        return np.array(self.peak_angle_deg), np.array(self.duration_fraction)


def _order_problem(runs: Sequence[Phase | None]) -> str | None:
    """Why a sequence of phase runs is not exactly STF, STE, SWF, SWE; None if it is."""
    if tuple(runs) == _PHASE_ORDER:
        return None
    if any(r is None for r in runs):
        return "unlabelled samples (safe mode) in the cycle"
    missing = [p.name for p in _PHASE_ORDER if p not in runs]
    if missing:
        return f"missing phase(s): {', '.join(missing)}"
    return "phases out of order: " + "->".join(Phase(r).name for r in runs)


def _stride(
    t_start: float,
    duration: float,
    times: Sequence[float],
    angles: Sequence[float],
    reason: str | None,
    min_cycle_s: float,
    max_cycle_s: float,
) -> StrideFeatures:
    """Assemble :class:`StrideFeatures`, adding the duration check to ``reason``."""
    if reason is None and not min_cycle_s <= duration <= max_cycle_s:
        reason = f"cycle duration {duration:.3f} s outside [{min_cycle_s:g}, {max_cycle_s:g}] s"
    previous = [t_start, *times[:3]]
    fractions = tuple((b - a) / duration for a, b in zip(previous, times, strict=True))
    return StrideFeatures(
        t_start,
        duration,
        tuple(angles),  # type: ignore[arg-type]
        tuple(times),  # type: ignore[arg-type]
        fractions,  # type: ignore[arg-type]
        reason is None,
        reason,
    )


def extract_features(
    t: np.ndarray,
    angle_deg: np.ndarray,
    phase_labels: np.ndarray,
    t_end: float | None = None,
    *,
    min_cycle_s: float = DEFAULT_MIN_CYCLE_S,
    max_cycle_s: float = DEFAULT_MAX_CYCLE_S,
    plateau_tolerance_deg: float = DEFAULT_PLATEAU_TOLERANCE_DEG,
) -> StrideFeatures:
    """Features of one gait cycle given as arrays.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Sample times [s], increasing, from the heel strike (first sample) to the
        last sample before the next heel strike.
    angle_deg : ndarray, shape (n,)
        Knee angle [deg], flexion positive.
    phase_labels : ndarray of int, shape (n,)
        FSM phase of each sample (:class:`Phase` values); any other value marks
        an unlabelled sample (e.g. -1 for safe mode).
    t_end : float, optional
        Time of the next heel strike [s]; one mean sample interval after
        ``t[-1]`` if omitted.
    min_cycle_s, max_cycle_s : float
        Plausible cycle durations [s].
    plateau_tolerance_deg : float
        A feature point's time is the first sample within this of the extremum [deg].

    Returns
    -------
    StrideFeatures
        Features; ``valid`` is False (with a reason) if a phase is missing or out
        of order, a sample is unlabelled, an angle is not finite, or the
        duration is implausible.
    """
    t = np.asarray(t, dtype=float)
    angle_deg = np.asarray(angle_deg, dtype=float)
    labels = np.asarray(phase_labels)
    if not (t.ndim == 1 and t.shape == angle_deg.shape == labels.shape and t.size >= 2):
        raise ValueError(
            f"t, angle_deg and phase_labels must be 1-D of equal length >= 2, got "
            f"{t.shape}, {angle_deg.shape}, {labels.shape}"
        )
    if t_end is None:
        t_end = float(t[-1] + (t[-1] - t[0]) / (t.size - 1))
    starts = np.flatnonzero(np.r_[True, labels[1:] != labels[:-1]])
    runs = [Phase(int(v)) if int(v) in Phase._value2member_map_ else None for v in labels[starts]]
    reason = _order_problem(runs)
    times, angles = [math.nan] * N_PHASES, [math.nan] * N_PHASES
    for phase, is_max in zip(_PHASE_ORDER, _IS_MAXIMUM, strict=True):
        index = np.flatnonzero(labels == phase)
        if index.size:
            # Minima of the sign-flipped angle, so that one comparison serves both kinds.
            depth = -angle_deg[index] if is_max else angle_deg[index]
            extremum = depth.min()
            first = index[np.argmax(depth <= extremum + plateau_tolerance_deg)]
            times[phase], angles[phase] = float(t[first]), float(-extremum if is_max else extremum)
    if reason is None and not np.all(np.isfinite(angle_deg)):
        reason = "non-finite knee angle in the cycle"
    t_start = float(t[0])
    return _stride(t_start, t_end - t_start, times, angles, reason, min_cycle_s, max_cycle_s)


@dataclass(slots=True)
class StrideFeatureTracker:
    """Streaming feature extraction: one sample at a time, constant memory.

    Feed every sample with its FSM phase; on each heel strike (an STF sample
    after a sample of another phase or of safe mode) the tracker returns the features of the
    cycle that just ended. Before the first heel strike nothing is returned.
    The result equals :func:`extract_features` on the same cycle's samples
    with ``t_end`` the time of the heel-strike sample.

    Parameters
    ----------
    min_cycle_s, max_cycle_s : float
        Plausible cycle durations [s].
    plateau_tolerance_deg : float
        A feature point's time is the first sample within this of the extremum [deg].
    """

    min_cycle_s: float = DEFAULT_MIN_CYCLE_S
    max_cycle_s: float = DEFAULT_MAX_CYCLE_S
    plateau_tolerance_deg: float = DEFAULT_PLATEAU_TOLERANCE_DEG
    _t_start: float | None = field(default=None, init=False)
    _last_phase: Phase | None = field(default=None, init=False)
    _started: bool = field(default=False, init=False)
    _runs: list[Phase | None] = field(default_factory=list, init=False)
    _extrema: list[_FirstArrival] = field(init=False)
    _finite: bool = field(default=True, init=False)

    def __post_init__(self) -> None:
        self._extrema = [_FirstArrival(self.plateau_tolerance_deg, is_max) for is_max in _IS_MAXIMUM]

    @property
    def in_stride(self) -> bool:
        """A cycle is in progress: a heel strike has been seen since the start."""
        return self._t_start is not None

    def update(self, t: float, angle_deg: float, phase: Phase | None) -> StrideFeatures | None:
        """Feed one sample (time [s], knee angle [deg], phase or None in safe mode).

        Returns
        -------
        StrideFeatures or None
            The features of the cycle closed by this sample's heel strike, else None.
        """
        result = None
        # The first sample cannot be told apart from the middle of a stance.
        heel_strike = self._started and phase is Phase.STF and self._last_phase is not Phase.STF
        if heel_strike:
            if self._t_start is not None:
                result = self._close(t)
            self._t_start = t
            self._runs.clear()
            for extremum in self._extrema:
                extremum.clear()
            self._finite = True
        self._started = True
        if self._t_start is not None:
            # Five runs already prove a bad order; more would only grow the list.
            if phase is not self._last_phase and len(self._runs) <= len(_PHASE_ORDER):
                self._runs.append(phase)
            if not math.isfinite(angle_deg):
                self._finite = False
            elif phase is not None:
                self._extrema[phase].update(t, angle_deg)
        self._last_phase = phase
        return result

    def _close(self, t_end: float) -> StrideFeatures:
        reason = _order_problem(self._runs)
        if reason is None and not self._finite:
            reason = "non-finite knee angle in the cycle"
        duration = t_end - self._t_start
        return _stride(
            self._t_start,
            duration,
            [e.time for e in self._extrema],
            [e.angle for e in self._extrema],
            reason,
            self.min_cycle_s,
            self.max_cycle_s,
        )


DEFAULT_MAX_SAMPLE_GAP_S = 0.02  # 2 % of a stride: a longer gap voids the stride it falls in
DEFAULT_RESTART_GAP_S = 1.0  # time going back by more than this: the stream restarted (a new trial)
MAX_COUNTED_GAP = 1e12  # samples one gap can count as missed


@dataclass
class ReceivedStrides:
    """Strides of a sample stream received over the network, where samples can be missed.

    In one process every sample reaches the :class:`StrideFeatureTracker`; a
    subscriber can miss some (it matched after the first ones, or its history
    overflowed in a stall) or see the stream start again (the plant restarted:
    a new trial from t = 0). Both are measured here instead of being averaged
    into the features unseen:

    - time going back by more than ``restart_gap_s``: a restart; the stride in
      progress is discarded;
    - a step longer than ``max_gap_s``: the stride in progress is discarded,
      since its features would be measured without those samples;
    - shorter gaps are counted, not acted on (a few ms move a feature point by
      at most that much).

    Missed samples are counted from the stream's own period, its smallest step
    so far. After a discard the next stride starts at the next heel strike seen
    (as at the start of a stream).

    Attributes
    ----------
    first_t : float
        Time of the first sample received [s] (NaN before it).
    samples_missed : int
        Samples missing from the gaps seen.
    strides_discarded : int
        Strides in progress discarded for a gap or a restart.
    restarts : int
        Restarts of the stream seen.
    """

    max_gap_s: float = DEFAULT_MAX_SAMPLE_GAP_S
    restart_gap_s: float = DEFAULT_RESTART_GAP_S
    first_t: float = math.nan
    samples_missed: int = 0
    strides_discarded: int = 0
    restarts: int = 0
    _tracker: StrideFeatureTracker = field(default_factory=StrideFeatureTracker, init=False)
    _last_t: float = field(default=math.nan, init=False)
    _period_s: float = field(default=math.inf, init=False)

    def update(self, t: float, angle_deg: float, phase: Phase | None) -> tuple[StrideFeatures | None, str]:
        """Feed one received sample (time [s], knee angle [deg], phase or None in safe mode).

        Returns
        -------
        stride : StrideFeatures or None
            The features of the cycle closed by this sample's heel strike, else None.
        notice : str
            What was wrong with the stream at this sample (a restart, a gap), or "".
        """
        notice = ""
        if math.isnan(self._last_t):
            self.first_t = t
        else:
            step = t - self._last_t
            if step < -self.restart_gap_s:
                self.restarts += 1
                notice = (f"sample time went back from {self._last_t:.3f} s to {t:.3f} s: the stream "
                          "restarted; the stride in progress is discarded")
                self._discard()
            elif step > 0:
                if step > 1.5 * self._period_s:
                    # Capped: a forged stamp can put the next sample 1e300 s later.
                    missed = round(min(step / self._period_s, MAX_COUNTED_GAP)) - 1
                    self.samples_missed += missed
                    notice = f"{missed} samples missed between t = {self._last_t:.3f} and {t:.3f} s"
                    if step > self.max_gap_s:
                        notice += "; the stride in progress is discarded"
                        self._discard()
                self._period_s = min(self._period_s, step)
        self._last_t = t
        return self._tracker.update(t, angle_deg, phase), notice

    def _discard(self) -> None:
        if self._tracker.in_stride:
            self.strides_discarded += 1
        self._tracker = StrideFeatureTracker(self._tracker.min_cycle_s, self._tracker.max_cycle_s,
                                             self._tracker.plateau_tolerance_deg)


class _FirstArrival:
    """Streaming extremum of one phase and the first sample within a tolerance of it.

    Exact, like the batch rule of :func:`extract_features`, in little memory: the first
    sample within ``tolerance`` of the final extremum beats every sample before it, so
    it is one of the running records (samples beyond all before them). Only the records
    still within ``tolerance`` of the extremum so far are kept: on a noisy plateau a
    handful, on a monotone approach the last ``tolerance`` worth of samples.
    """

    __slots__ = ("tolerance", "sign", "best", "records")

    def __init__(self, tolerance: float, is_max: bool) -> None:
        self.tolerance = tolerance
        self.sign = -1.0 if is_max else 1.0  # minima of sign * angle
        self.best = math.nan
        self.records: deque[tuple[float, float]] = deque()

    def clear(self) -> None:
        self.best = math.nan
        self.records.clear()

    def update(self, t: float, angle_deg: float) -> None:
        depth = self.sign * angle_deg
        if not depth >= self.best:  # also the first sample, against NaN
            self.best = depth
            self.records.append((t, depth))
        while self.records[0][1] > self.best + self.tolerance:
            self.records.popleft()

    @property
    def time(self) -> float:
        return self.records[0][0] if self.records else math.nan

    @property
    def angle(self) -> float:
        return self.sign * self.best


def average_features(strides: Sequence[StrideFeatures]) -> tuple[np.ndarray, np.ndarray, int]:
    """Mean features over the valid strides only.

    Returns
    -------
    P : ndarray, shape (4,)
        Mean angle features [deg]; NaN if no stride is valid.
    D : ndarray, shape (4,)
        Mean duration features [fraction]; NaN if no stride is valid.
    n_valid : int
        Number of strides averaged.
    """
    valid = [s for s in strides if s.valid]
    if not valid:
        return np.full(N_PHASES, np.nan), np.full(N_PHASES, np.nan), 0
    P = np.mean([s.peak_angle_deg for s in valid], axis=0)
    D = np.mean([s.duration_fraction for s in valid], axis=0)
    return P, D, len(valid)


class TaskTargets(StrictModel):
    """Target features of one task (see ``config/targets.yaml`` for the derivation)."""

    peak_angle_deg: tuple[float, float, float, float] = Field(
        description="P_d for STF, STE, SWF, SWE [deg]"
    )
    duration_fraction: tuple[float, float, float, float] = Field(
        description="D_d for STF, STE, SWF, SWE [fraction of the gait cycle]"
    )

    @model_validator(mode="after")
    def _plausible(self) -> TaskTargets:
        if self.peak_angle_deg[Phase.SWE] < 0.0:
            raise ValueError(
                "peak_angle_deg: the SWE target cannot lie below the 0 deg extension stop"
            )
        if min(self.duration_fraction) <= 0.0 or sum(self.duration_fraction) >= 1.0:
            raise ValueError("duration_fraction: each must be positive and their sum below 1")
        return self


class TargetsFile(StrictModel):
    tasks: dict[str, TaskTargets]


@dataclass(frozen=True, slots=True)
class Targets:
    """Target features of a task.

    Attributes
    ----------
    task : str
        Task name (``treadmill``, ``level_ground``).
    peak_angle_deg : ndarray, shape (4,)
        P_d [deg].
    duration_fraction : ndarray, shape (4,)
        D_d [fraction of the gait cycle].
    """

    task: str
    peak_angle_deg: np.ndarray
    duration_fraction: np.ndarray

    def errors(self, P: np.ndarray, D: np.ndarray) -> np.ndarray:
        """PICE state per phase, ``[P - P_d, D - D_d]``: shape (4, 2), [deg] and [fraction]."""
        return np.column_stack(
            [np.asarray(P) - self.peak_angle_deg, np.asarray(D) - self.duration_fraction]
        )


def load_targets(task: str, path: str | Path | None = None) -> Targets:
    """Target features of ``task`` from ``path`` (the packaged ``config/targets.yaml`` by default).

    Raises
    ------
    kneesim_core.config.ConfigError
        If the file is invalid or has no such task.
    """
    path = DEFAULT_TARGETS_PATH if path is None else Path(path)
    tasks = load_model(TargetsFile, path).tasks
    if task not in tasks:
        raise ConfigError(
            f"{path}: tasks: no task {task!r} (available: {', '.join(sorted(tasks))})"
        )
    entry = tasks[task]
    return Targets(task, np.array(entry.peak_angle_deg), np.array(entry.duration_fraction))


# Winter (2009), Biomechanics and Motor Control of Human Movement, Appendix A:
# one young adult, 1.43 m/s, stride 0.987 s, toe-off at 61 %.
_WINTER_PERCENT = (
    0,
    4,
    9,
    13,
    17,
    22,
    26,
    30,
    35,
    39,
    43,
    48,
    52,
    57,
    61,
    65,
    70,
    74,
    78,
    83,
    87,
    91,
    96,
    100,
)
_WINTER_KNEE_DEG = (
    -0.6, 5.1, 12.1, 16.2, 15.2, 12.3, 10.1, 8.2, 6.4, 5.2, 6.2, 10.9,
    19.6, 32.4, 47.6, 60.4, 66.5, 63.9, 54.2, 40.0, 22.6, 5.8, -2.6, -0.8,
)  # fmt: skip
# The feature points Winter states in the text (percent, deg).
_WINTER_FEATURES = ((14.0, 16.3), (39.0, 5.2), (71.0, 66.6), (97.0, -3.0))


@dataclass(frozen=True)
class NormativeKneeCurve:
    """Winter's normative knee angle over the gait cycle and a periodic interpolant.

    Attributes
    ----------
    percent : ndarray, shape (24,)
        Tabulated points [% gait cycle], heel strike at 0.
    angle_deg : ndarray, shape (24,)
        Tabulated knee flexion [deg].
    feature_percent, feature_angle_deg : ndarray, shape (4,)
        The feature points the text states: 16.3 deg near 14 %, 5.2 near 39 %,
        66.6 near 71 %, -3.0 near 97 %.

    Notes
    -----
    The table alone misses two stated feature points: a periodic cubic spline
    through it peaks at 16.37 deg (13.9 %) and bottoms out at -2.7 deg (96.7 %),
    because the tabulated points straddle the extrema. The interpolant is
    therefore a periodic cubic spline through the table *and* the four stated
    feature points; its extrema are then within 0.02 deg of the stated values
    and within 0.3 % of the cycle of their stated locations. The table's 0 %
    and 100 % values differ by 0.2 deg (two different heel strikes); for
    periodicity the 100 % point takes the 0 % value.
    """

    percent: np.ndarray
    angle_deg: np.ndarray
    feature_percent: np.ndarray
    feature_angle_deg: np.ndarray
    _spline: CubicSpline = field(repr=False)

    def __call__(self, percent: np.ndarray | float) -> np.ndarray:
        """Knee angle [deg] at ``percent`` of the cycle (any real; period 100)."""
        return self._spline(np.mod(percent, 100.0))

    def extrema(self, resolution: float = 0.001) -> tuple[np.ndarray, np.ndarray]:
        """The interpolant's four feature points (STF max, STE min, SWF max, SWE min).

        Returns
        -------
        percent : ndarray, shape (4,)
            Location [% gait cycle], to ``resolution``.
        angle_deg : ndarray, shape (4,)
            Value [deg].
        """
        x = np.arange(0.0, 100.0, resolution)
        y = self._spline(x)
        percent, angle = np.empty(N_PHASES), np.empty(N_PHASES)
        windows = ((0.0, 30.0), (20.0, 55.0), (55.0, 85.0), (80.0, 100.0))
        for i, ((low, high), is_max) in enumerate(zip(windows, _IS_MAXIMUM, strict=True)):
            inside = np.flatnonzero((x >= low) & (x < high))
            best = inside[np.argmax(y[inside]) if is_max else np.argmin(y[inside])]
            percent[i], angle[i] = x[best], y[best]
        return percent, angle


@lru_cache(maxsize=1)
def normative_knee_curve() -> NormativeKneeCurve:
    """Winter's normative knee curve (table, stated feature points, periodic interpolant)."""
    knots = dict(zip(map(float, _WINTER_PERCENT), _WINTER_KNEE_DEG, strict=True))
    knots.update(_WINTER_FEATURES)
    knots[100.0] = knots[0.0]
    x = np.array(sorted(knots))
    spline = CubicSpline(x, [knots[k] for k in x], bc_type="periodic")
    arrays = [
        np.array(_WINTER_PERCENT, dtype=float),
        np.array(_WINTER_KNEE_DEG),
        np.array([p for p, _ in _WINTER_FEATURES]),
        np.array([a for _, a in _WINTER_FEATURES]),
    ]
    for a in arrays:
        a.setflags(write=False)
    return NormativeKneeCurve(*arrays, spline)
