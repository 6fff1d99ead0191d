"""Gait-event (phase-transition) detectors of the FSM.

Two interchangeable detectors answer, one sample at a time, whether the event
that ends the current phase has happened:

- :class:`ThresholdDetector`, the lab's hard rules (the baseline): every
  condition of a rule must hold on the raw sample (logical AND);
- :class:`DempsterShaferDetector`, several independent sources of evidence
  combined with Dempster's rule (:mod:`knee_fsm_ic.evidence`).

Both follow :class:`TransitionDetector`: ``check(phase, sample, time_in_phase,
context)`` with explicit time, called on *every* valid sample in order (the
detectors keep filter state), and both refuse to fire before ``dwell_s`` in
the phase. Sign conventions: knee flexion positive, velocity positive in
flexion, pylon load positive in compression. Inputs arrive in SI units; the
rules are written in degrees, like the impedance.

The transitions, in the only order the FSM allows:

- STF->STE, stance flexion peak: knee flexed and flexion stopped;
- STE->SWF, toe-off: the pylon unloads (the knee is starting to flex);
- SWF->SWE, swing flexion peak: knee flexed, flexion stopped, foot unloaded;
- SWE->STF, heel strike: the pylon loads.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple, Protocol

from kneesim_core.sample import SensorSample

from knee_fsm_ic.controller_kinds import Detector
from knee_fsm_ic.evidence import MassAssignment, Masses, dempster, ramp_masses
from knee_fsm_ic.impedance import Phase
from knee_fsm_ic.settings import (
    ControllerConfig,
    DempsterShaferSettings,
    RampSettings,
    ThresholdSettings,
    TimingSettings,
)

SourceMasses = tuple[tuple[str, MassAssignment], ...]

_FLEXION_RULE = ("flexion", "velocity")
_LOAD_RULE = ("load",)
_MET = (1.0, 0.0, 0.0)
_NOT_MET = (0.0, 1.0, 0.0)


class VelocityEstimator:
    """First-order low-pass differentiator with explicit, possibly irregular, time steps.

    The finite-difference slope of the input goes through a first-order
    low-pass, ``v += a (dx / dt - v)`` with ``a = 1 - exp(-2 pi f_c dt)`` (the
    exact step response of the lag): in continuous time ``s / (tau s + 1)`` with
    ``tau = 1 / (2 pi f_c)``, a differentiator above which noise is no longer
    amplified, and exact for a ramp whatever the time steps. This is the
    filter the plant applies to its velocity channel (``gait_sim.plant``); it
    synthesises that channel in tests and conditions the knee angle inside
    :class:`DempsterShaferDetector`, which also uses the input low-passed by
    the same lag (``value``).

    Parameters
    ----------
    cutoff_hz : float
        Cutoff frequency f_c [Hz], > 0.
    """

    def __init__(self, cutoff_hz: float) -> None:
        if not cutoff_hz > 0.0:
            raise ValueError(f"cutoff_hz must be positive, got {cutoff_hz}")
        self._rate = 2.0 * math.pi * cutoff_hz  # 1 / tau [1/s]
        self.reset()

    def reset(self) -> None:
        """Forget the signal; the next sample restarts the filter at rest."""
        self._t: float | None = None
        self._x = 0.0  # previous input
        self.value = 0.0  # low-passed input, unit of x
        self.velocity = 0.0  # low-passed slope, unit of x per second

    def update(self, t: float, x: float) -> float:
        """Feed one sample ``x`` at time ``t`` [s]; returns the velocity estimate.

        A sample at a time not later than the previous one leaves the state unchanged.
        """
        if self._t is None:
            self._t, self._x, self.value, self.velocity = t, x, x, 0.0
            return 0.0
        dt = t - self._t
        if dt > 0.0:
            a = 1.0 - math.exp(-self._rate * dt)
            self.velocity += a * ((x - self._x) / dt - self.velocity)
            self.value += a * (x - self.value)
            self._t, self._x = t, x
        return self.velocity


@dataclass(slots=True)
class PhaseContext:
    """What the controller knows about the gait beyond the current sample.

    Attributes
    ----------
    body_weight_n : float
        Subject's body weight [N] (threshold detector: load thresholds; DS
        detector: only the initial stance-load estimate).
    expected_duration_s : list of float
        Expected duration of each phase [s], indexed by :class:`Phase`: a running
        estimate of the measured durations (time evidence of the DS detector).
    ema_weight : float
        Weight of the newest measured duration in the running estimate.
    """

    body_weight_n: float
    expected_duration_s: list[float]
    ema_weight: float

    @classmethod
    def from_timing(cls, body_weight_n: float, timing: TimingSettings) -> PhaseContext:
        """Context with nominal phase durations from the configuration."""
        if not body_weight_n > 0.0:
            raise ValueError(f"body_weight_n must be positive, got {body_weight_n}")
        expected = [timing.nominal_stride_s * f for f in timing.nominal_phase_fractions]
        return cls(float(body_weight_n), expected, timing.duration_ema_weight)

    def record(self, phase: Phase, duration_s: float) -> None:
        """Fold the measured duration [s] of a completed phase into its estimate.

        The measurement is clamped to half and twice the current estimate so that
        one spurious transition cannot wreck the estimate, while a genuine change of
        walking speed still takes over within a few strides.
        """
        expected = self.expected_duration_s[phase]
        measured = min(max(duration_s, 0.5 * expected), 2.0 * expected)
        self.expected_duration_s[phase] = expected + self.ema_weight * (measured - expected)


class TransitionDecision(NamedTuple):
    """One detector answer (a named tuple: built on every sample, so kept cheap).

    Attributes
    ----------
    fires : bool
        True if the FSM should move to the next phase now.
    belief : float
        Bel(T) of the combined evidence (threshold detector: 1 if every
        condition holds, else 0).
    conflict : float
        Dempster conflict K of the combination (threshold detector: 0).
    source_names : tuple of str
        Names of the sources (threshold detector: of the hard conditions).
    source_masses : tuple of (float, float, float)
        Each source's ``(m(T), m(N), m(Theta))`` (threshold detector: a
        condition that holds is certain T, one that does not is certain N).
    """

    fires: bool
    belief: float
    conflict: float
    source_names: tuple[str, ...]
    source_masses: tuple[Masses, ...]

    def sources(self) -> SourceMasses:
        """The per-source masses as validated :class:`MassAssignment` records."""
        return tuple(
            (name, MassAssignment(*m))
            for name, m in zip(self.source_names, self.source_masses, strict=True)
        )


class TransitionDetector(Protocol):
    """Interface shared by the detectors."""

    def check(
        self, phase: Phase, sample: SensorSample, time_in_phase: float, context: PhaseContext
    ) -> TransitionDecision:
        """Whether the event ending ``phase`` has happened, as of ``sample``."""
        ...

    def reset(self) -> None:
        """Forget all filter and phase state."""
        ...


class ThresholdDetector:
    """The lab's hard-threshold rules (pice-parameters.md), as a baseline.

    - STF->STE: angle > ``stance_flexion_deg`` AND velocity <= ``stopped_velocity_deg_s``;
    - STE->SWF: load < ``unloading_fraction_bw`` x body weight;
    - SWF->SWE: angle > ``swing_flexion_deg`` AND velocity <= ``stopped_velocity_deg_s``;
    - SWE->STF: load > ``loading_fraction_bw`` x body weight;

    each only after ``dwell_s`` in the phase, on the raw sample (no filtering).

    Parameters
    ----------
    settings : ThresholdSettings
        Thresholds.
    dwell_s : float
        Minimum time in a phase [s].
    """

    def __init__(self, settings: ThresholdSettings, dwell_s: float) -> None:
        self._s = settings
        self._dwell = dwell_s

    def reset(self) -> None:
        """Stateless: nothing to forget."""

    def check(
        self, phase: Phase, sample: SensorSample, time_in_phase: float, context: PhaseContext
    ) -> TransitionDecision:
        s = self._s
        if phase is Phase.STF or phase is Phase.SWF:
            flexion = s.stance_flexion_deg if phase is Phase.STF else s.swing_flexion_deg
            names = _FLEXION_RULE
            met = (
                math.degrees(sample.knee_angle) > flexion,
                math.degrees(sample.knee_velocity) <= s.stopped_velocity_deg_s,
            )
        elif phase is Phase.STE:
            names = _LOAD_RULE
            met = (sample.pylon_load < s.unloading_fraction_bw * context.body_weight_n,)
        else:
            names = _LOAD_RULE
            met = (sample.pylon_load > s.loading_fraction_bw * context.body_weight_n,)
        every = all(met)
        return TransitionDecision(
            every and time_in_phase >= self._dwell,
            1.0 if every else 0.0,
            0.0,
            names,
            tuple(_MET if ok else _NOT_MET for ok in met),
        )


_STF_SOURCES = ("flexion", "velocity", "peak_drop", "load", "time")
_STE_SOURCES = ("load", "flexion_rise", "time")
_SWF_SOURCES = ("flexion", "velocity", "peak_drop", "load", "time")
_SWE_SOURCES = ("load", "extension", "time")


def _median3(a: float, b: float, c: float) -> float:
    if a > b:
        a, b = b, a
    if c <= a:
        return a
    return b if c >= b else c


def _ramp(settings: RampSettings) -> tuple[float, float, float, float]:
    return settings.threshold, settings.width, settings.max_belief, settings.max_disbelief


class DempsterShaferDetector:
    """Transition detection by Dempster-Shafer combination of several sources.

    Signal conditioning (the detector's own, on every sample): a median of
    the last three samples of knee angle and pylon load removes single-sample
    spikes without delaying real edges by more than one sample; the median
    angle then goes through a :class:`VelocityEstimator` at
    ``signal_cutoff_hz``, which gives the smoothed angle and the velocity the
    sources use. The plant's own velocity channel is not used: a single
    angle spike corrupts a differentiated velocity for several samples, which
    a median cannot undo afterwards.

    Load is normalised by a running estimate of the stance load: the mean load
    over each detected stance (STF and STE), averaged over strides, started at
    body weight and clamped to ``stance_load_range_bw``. The load thresholds are
    therefore fractions of what this subject puts through the pylon, and one
    parameter set serves all subjects; the mean rather than the peak keeps the
    heel-strike transient out of the estimate. Time evidence compares time in
    phase with the expected phase duration kept in :class:`PhaseContext`.

    Sources per transition (each a :func:`~knee_fsm_ic.evidence.ramp_mass`; the
    names in brackets are those of the decision's record):

    - STF->STE: knee flexed ("flexion", a precondition: strong against when
      extended, weak for when flexed), knee extending ("velocity"), angle below
      its in-phase maximum ("peak_drop", one-sided), load ("load": against until
      the stance has carried load, then for when the foot unloads), time in
      phase ("time");
    - STE->SWF: foot unloaded ("load"), knee flexing above its in-phase minimum
      ("flexion_rise", one-sided and weak, so that a knee that flexes only after
      toe-off does not delay the event), time;
    - SWF->SWE: flexion, velocity, peak_drop as for STF, foot loaded ("load",
      one-sided), time;
    - SWE->STF: foot loaded ("load"), knee extended ("extension", one-sided and
      weak), time (weak against, so that loading early in swing, a stumble, is
      still taken as contact).

    The one-sided load sources of STF and SWF let the FSM catch up when it has
    lost step with the gait: a foot that unloads during STF after carrying at
    least ``stance_loaded_fraction`` of the stance load (a missed stance peak)
    ends stance flexion, and a foot that loads during SWF (a missed swing peak)
    ends swing flexion, so that swing or stance impedance is back within two
    dwell times instead of a whole step later. An STF that never carried load
    (a start with the foot in the air, a spurious heel strike in swing) is not
    hurried on: its stiff stance impedance is the safe state to land in. For the
    same reason the flexion preconditions are weaker against than the load
    sources are for.

    The transition fires when the combined Bel(T) has stayed at or above
    ``belief_threshold`` for the transition's ``confirm_s`` and at least
    ``dwell_s`` has passed in the phase. A few milliseconds of confirmation
    keep noise that briefly lifts Bel(T) over the threshold from firing: the
    load is only median-filtered, and on the tests' noisy synthetic gait (knee
    angle noise 1 deg) about 80 % of the stance peaks fire early without it.

    Parameters
    ----------
    settings : DempsterShaferSettings
        Sources and firing rule.
    dwell_s : float
        Minimum time in a phase [s].
    """

    def __init__(self, settings: DempsterShaferSettings, dwell_s: float) -> None:
        self._threshold = settings.belief_threshold
        self._dwell = dwell_s
        self._load_weight = settings.stance_load_ema_weight
        self._load_range = settings.stance_load_range_bw
        self._stance_loaded = settings.stance_loaded_fraction
        stf, ste, swf, swe = (
            settings.stf_to_ste,
            settings.ste_to_swf,
            settings.swf_to_swe,
            settings.swe_to_stf,
        )
        self._stf = tuple(
            map(
                _ramp,
                (
                    stf.flexion_deg,
                    stf.extension_velocity_deg_s,
                    stf.peak_drop_deg,
                    stf.unloaded_fraction,
                    stf.time_fraction,
                ),
            )
        )
        self._ste = tuple(
            map(_ramp, (ste.unloaded_fraction, ste.flexion_rise_deg, ste.time_fraction))
        )
        self._swf = tuple(
            map(
                _ramp,
                (
                    swf.flexion_deg,
                    swf.extension_velocity_deg_s,
                    swf.peak_drop_deg,
                    swf.loaded_fraction,
                    swf.time_fraction,
                ),
            )
        )
        self._swe = tuple(map(_ramp, (swe.loaded_fraction, swe.extension_deg, swe.time_fraction)))
        self._confirm = tuple(block.confirm_s for block in (stf, ste, swf, swe))  # by Phase
        self._angle = VelocityEstimator(settings.signal_cutoff_hz)
        self.reset()

    def reset(self) -> None:
        """Forget filters, the stance-load estimate and the in-phase state."""
        self._angle.reset()
        self._raw_angle: tuple[float, float] | None = None  # two previous samples [deg]
        self._raw_load: tuple[float, float] = (0.0, 0.0)  # [N]
        self._stance_load: float | None = None  # [N]
        self._stance_sum = 0.0  # [N], load summed over the samples of this stance
        self._stance_count = 0
        self._phase: Phase | None = None
        self._time_in_phase = 0.0
        self._max_angle = 0.0  # in-phase extremes of the smoothed angle [deg]
        self._min_angle = 0.0
        self._max_load = 0.0  # in-phase maximum of the median load [N]
        self._confirm_since: float | None = None  # time Bel(T) first reached the threshold

    @property
    def stance_load_n(self) -> float | None:
        """The running stance-load estimate [N], None before the first sample."""
        return self._stance_load

    def check(
        self, phase: Phase, sample: SensorSample, time_in_phase: float, context: PhaseContext
    ) -> TransitionDecision:
        angle, velocity, load = self._condition(sample)
        if self._stance_load is None:
            self._stance_load = self._clamp_load(context.body_weight_n, context)
        if phase is not self._phase or time_in_phase < self._time_in_phase:
            self._enter(phase, angle, context)
        self._time_in_phase = time_in_phase
        if angle > self._max_angle:
            self._max_angle = angle
        elif angle < self._min_angle:
            self._min_angle = angle
        if load > self._max_load:
            self._max_load = load
        if phase is Phase.STF or phase is Phase.STE:
            self._stance_sum += load
            self._stance_count += 1

        names, masses = self._sources(
            phase,
            angle,
            velocity,
            load / self._stance_load,
            time_in_phase / context.expected_duration_s[phase],
        )
        belief, _, _, conflict = dempster(masses)
        fires = False
        if belief >= self._threshold and time_in_phase >= self._dwell:
            if self._confirm_since is None:
                self._confirm_since = time_in_phase
            fires = time_in_phase - self._confirm_since >= self._confirm[phase]
        else:
            self._confirm_since = None
        return TransitionDecision(fires, belief, conflict, names, masses)

    def _condition(self, sample: SensorSample) -> tuple[float, float, float]:
        """Median-of-3 angle [deg] and load [N], then the smoothed angle and its velocity."""
        angle = math.degrees(sample.knee_angle)
        load = sample.pylon_load
        if self._raw_angle is None:
            self._raw_angle = (angle, angle)
            self._raw_load = (load, load)
        a1, a2 = self._raw_angle
        l1, l2 = self._raw_load
        self._raw_angle = (a2, angle)
        self._raw_load = (l2, load)
        velocity = self._angle.update(sample.t, _median3(a1, a2, angle))
        return self._angle.value, velocity, _median3(l1, l2, load)

    def _clamp_load(self, load: float, context: PhaseContext) -> float:
        low, high = self._load_range
        return min(max(load, low * context.body_weight_n), high * context.body_weight_n)

    def _enter(self, phase: Phase, angle: float, context: PhaseContext) -> None:
        """Reset the in-phase state; after a stance, fold its mean load into the estimate."""
        if self._phase is Phase.STE and phase is not Phase.STE and self._stance_count:
            mean = self._clamp_load(self._stance_sum / self._stance_count, context)
            self._stance_load += self._load_weight * (mean - self._stance_load)
        if phase is Phase.STF or (phase is Phase.STE and self._phase is not Phase.STF):
            self._stance_sum, self._stance_count = 0.0, 0
        self._phase = phase
        self._max_angle = self._min_angle = angle
        self._max_load = 0.0
        self._confirm_since = None

    def _sources(
        self, phase: Phase, angle: float, velocity: float, load: float, tau: float
    ) -> tuple[tuple[str, ...], tuple[Masses, ...]]:
        """Names and masses of the sources of the transition that ends ``phase``.

        ``angle`` [deg] and ``velocity`` [deg/s] are smoothed, ``load`` is a
        fraction of the stance load, ``tau`` a fraction of the expected phase duration.
        """
        if phase is Phase.STF:
            flexion, velocity_ramp, drop, unloaded, time = self._stf
            # Before this stance has carried load there is no stance peak to pass: the
            # load source then speaks against the event, as strongly as it would for
            # it. An STF entered in the air (start-up, spurious heel strike) so keeps
            # the stiff stance impedance until the foot lands, rather than being hurried
            # into swing flexion; once loaded, unloading ends stance flexion.
            if self._max_load >= self._stance_loaded * self._stance_load:
                load_mass = ramp_masses(load, *unloaded, True)
            else:
                load_mass = (0.0, unloaded[2], 1.0 - unloaded[2])
            return _STF_SOURCES, (
                ramp_masses(angle, *flexion),
                ramp_masses(-velocity, *velocity_ramp),
                ramp_masses(self._max_angle - angle, *drop),
                load_mass,
                ramp_masses(tau, *time),
            )
        if phase is Phase.STE:
            unloaded, rise, time = self._ste
            return _STE_SOURCES, (
                ramp_masses(load, *unloaded, True),
                ramp_masses(angle - self._min_angle, *rise),
                ramp_masses(tau, *time),
            )
        if phase is Phase.SWF:
            flexion, velocity_ramp, drop, loaded, time = self._swf
            return _SWF_SOURCES, (
                ramp_masses(angle, *flexion),
                ramp_masses(-velocity, *velocity_ramp),
                ramp_masses(self._max_angle - angle, *drop),
                ramp_masses(load, *loaded),
                ramp_masses(tau, *time),
            )
        loaded, extension, time = self._swe
        return _SWE_SOURCES, (
            ramp_masses(load, *loaded),
            ramp_masses(angle, *extension, True),
            ramp_masses(tau, *time),
        )


# Each name of knee_fsm_ic.controller_kinds.DETECTORS, and how its detector is built from the
# configuration (a test checks that the two name the same detectors).
DETECTOR_BUILDERS: dict[Detector, Callable[[ControllerConfig], TransitionDetector]] = {
    "ds": lambda config: DempsterShaferDetector(config.dempster_shafer, config.dwell_s),
    "threshold": lambda config: ThresholdDetector(config.threshold, config.dwell_s),
}


def make_detector(config: ControllerConfig) -> TransitionDetector:
    """The detector ``config.detector`` names, with its settings and ``dwell_s``."""
    return DETECTOR_BUILDERS[config.detector](config)
