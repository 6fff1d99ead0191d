"""Finite-state-machine impedance controller of the powered knee.

:class:`FsmImpedanceController` runs one sample at a time on the sample's own
clock (``SensorSample.t``; no wall clock), so it behaves the same in lock-step
simulation, in replay from a bag and on a device. Per sample it validates the
input, asks the transition detector whether the current phase has ended,
moves through STF -> STE -> SWF -> SWE -> STF (never in any other order) and
returns the impedance torque of the phase in force, saturated at the torque
limit.

Safety behaviour, all documented here and reported as events:

- *Rejected samples.* A sample with a non-finite time, angle, velocity or
  load, or a time not after the previous sample's, is ignored (the FSM and
  the detector do not see it) and counted in ``rejected_samples``. The last
  torque is held for up to ``hold_rejected_samples`` rejected samples in a
  row, long enough to ride out a dropped packet; beyond that the command is
  0 Nm (motor off, the knee is passive) and a ``sensor`` fault is reported
  once per run of bad samples.
- *Timeout.* If no transition happens for ``timeout_s`` in one phase (no
  heel strike ever comes, the user stopped walking, a detector cannot fire),
  the controller enters *safe mode* and reports a ``timeout`` fault. In safe
  mode ``phase`` is None and the torque is ``safe_impedance``, a stance-like
  support that keeps a loaded knee from buckling. Safe mode ends through
  fresh gait evidence from the same detector: first toe-off evidence (the
  foot is, or becomes, unloaded), then heel-strike evidence, upon which the
  FSM restarts in STF. Safe mode itself never times out: it is the state to
  wait in.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from kneesim_core.sample import SensorSample

from knee_fsm_ic.detectors import (
    PhaseContext,
    SourceMasses,
    TransitionDecision,
    TransitionDetector,
    make_detector,
)
from knee_fsm_ic.impedance import (
    DEFAULT_TORQUE_LIMIT_NM,
    ImpedanceBounds,
    ImpedanceHolder,
    ImpedanceSet,
    Phase,
    PhaseImpedance,
    impedance_torque,
)
from knee_fsm_ic.settings import ControllerConfig, load_controller_config


@dataclass(frozen=True, slots=True)
class GaitEvent:
    """One phase transition, with the evidence that fired it.

    Attributes
    ----------
    t : float
        Time of the sample on which the transition fired [s].
    from_phase : Phase or None
        Phase left; None when the FSM restarts from safe mode.
    to_phase : Phase
        Phase entered. ``to_phase is Phase.STF`` is a heel strike and starts a
        gait cycle; STE -> SWF is toe-off.
    belief : float
        Combined Bel(T) when it fired.
    conflict : float
        Dempster conflict K when it fired (0 for the threshold detector).
    sources : tuple of (str, MassAssignment)
        Per-source masses when it fired.
    stride : int
        Completed gait cycles (SWE -> STF transitions) including this one.
    """

    t: float
    from_phase: Phase | None
    to_phase: Phase
    belief: float
    conflict: float
    sources: SourceMasses
    stride: int


@dataclass(frozen=True, slots=True)
class FaultEvent:
    """A safety event.

    Attributes
    ----------
    t : float
        Time [s] of the last valid sample when it happened.
    kind : str
        ``"timeout"`` (entered safe mode) or ``"sensor"`` (rejected samples
        exceeded the hold, torque set to 0 Nm).
    phase : Phase or None
        Phase at the time (None in safe mode).
    message : str
        Human-readable detail.
    """

    t: float
    kind: str
    phase: Phase | None
    message: str


def sample_is_usable(sample: SensorSample, last_t: float | None) -> bool:
    """True if every signal the controllers use is finite and time moves forward."""
    return (
        math.isfinite(sample.t)
        and math.isfinite(sample.knee_angle)
        and math.isfinite(sample.knee_velocity)
        and math.isfinite(sample.pylon_load)
        and (last_t is None or sample.t > last_t)
    )


JOIN_LOADED_FRACTION = 0.2  # of body weight: above it, a first sample is stance
# A first sample's knee counts as moving beyond this speed [rad/s]. A fresh trial's first
# velocity is one filtered difference of two noisy angles: on every shipped subject and
# task, plant seeds 0-9, it lay in -0.17..+0.50 rad/s for a knee at rest; mid-swing the
# knee moves at 5-7 rad/s.
START_MOVING_RAD_S = 1.0
# An unloaded knee at rest flexed beyond this is at its swing peak [deg]: midway between the
# stance flexion peak (15-20 deg in normative gait, 6-10 deg on the plant) and the swing peak
# (about 60 deg; the plant starts a fresh trial at 55 deg).
START_SWING_FLEXION_DEG = 30.0


def phase_from_sensors(sample: SensorSample, body_weight_n: float) -> Phase:
    """The phase a controller starts in, from its first sample.

    ================================  =================  =====
    pylon load                        knee               phase
    ================================  =================  =====
    > ``JOIN_LOADED_FRACTION`` BW     not extending      STF
    > ``JOIN_LOADED_FRACTION`` BW     extending          STE
    below                             flexing            SWF
    below                             extending          SWE
    below                             at rest, flexed    SWF
    below                             at rest, extended  STF
    ================================  =================  =====

    Moving is a speed above ``START_MOVING_RAD_S``; flexed is beyond
    ``START_SWING_FLEXION_DEG``. An unloaded knee at rest is either at its swing
    peak (SWF, whose end, the peak, the detector then finds) or extended on a
    load reading that has not risen yet: the plant's load cell is low-passed
    from 0 N, so its first samples read unloaded even where the reactive person
    starts at a heel strike; STF's detector waits for the flexion peak there.
    A controller that assumed STF applied the stiff stance impedance to
    whatever the knee did: the plant starts a scripted trial with the knee at
    its swing peak (55 deg, unloaded), where STF's 3.6 Nm/deg towards 0 deg
    commanded -198 Nm, -80 Nm after saturation, for the first 20 ms; a
    controller restarted mid-stride met the same.
    """
    loaded = sample.pylon_load > JOIN_LOADED_FRACTION * body_weight_n
    extending = sample.knee_velocity < -START_MOVING_RAD_S
    if loaded:
        return Phase.STE if extending else Phase.STF
    if extending:
        return Phase.SWE
    if sample.knee_velocity > START_MOVING_RAD_S:
        return Phase.SWF
    return Phase.SWF if math.degrees(sample.knee_angle) > START_SWING_FLEXION_DEG else Phase.STF


class ImpedanceControllerBase:
    """What every impedance controller of the knee shares.

    The impedance set in force with its bounds (:class:`ImpedanceHolder`),
    rejection of unusable samples and the torque held while they last.

    Parameters
    ----------
    impedance : ImpedanceSet
        Initial impedance, inside ``bounds``.
    bounds : ImpedanceBounds
        Admissible ranges for updates.
    torque_limit_nm : float
        Torque saturation [Nm].
    hold_rejected_samples : int
        Rejected samples in a row during which the last torque is held; after
        them the command is 0 Nm.
    """

    def __init__(
        self,
        impedance: ImpedanceSet,
        bounds: ImpedanceBounds,
        torque_limit_nm: float = DEFAULT_TORQUE_LIMIT_NM,
        hold_rejected_samples: int = 20,
    ) -> None:
        self._holder = ImpedanceHolder(impedance, bounds, torque_limit_nm)
        self._hold = hold_rejected_samples
        self._last_t: float | None = None
        self._torque = 0.0
        self._bad_run = 0
        self._pending: ImpedanceSet | None = None
        self.rejected_samples = 0

    @property
    def impedance(self) -> ImpedanceSet:
        """The impedance set in force."""
        return self._holder.impedance

    @property
    def bounds(self) -> ImpedanceBounds:
        return self._holder.bounds

    @property
    def torque_limit_nm(self) -> float:
        return self._holder.torque_limit

    @property
    def torque(self) -> float:
        """The last torque command [Nm]."""
        return self._torque

    def set_impedance(self, new: ImpedanceSet) -> tuple[bool, str | None]:
        """Replace all twelve parameters if every one is in bounds.

        Returns
        -------
        accepted : bool
            True if ``new`` is in force from the next sample on.
        reason : str or None
            Why it was refused, naming phase and parameter; None if accepted.
        """
        return self._holder.set_impedance(new)

    def set_phase_impedance(self, phase: Phase, value: PhaseImpedance) -> tuple[bool, str | None]:
        """Replace one phase's K, theta_e and C if in bounds; see :meth:`set_impedance`."""
        return self._holder.set_phase_impedance(phase, value)

    @property
    def pending_impedance(self) -> ImpedanceSet | None:
        """The set queued by :meth:`queue_impedance`, not yet in force; None if none."""
        return self._pending

    def queue_impedance(self, new: ImpedanceSet) -> tuple[bool, str | None]:
        """Validate ``new`` now and put it in force at the next heel strike (entry to STF).

        This is how the impedance-update loop changes the impedance, in the
        in-process loop and in the ROS graph alike: never in the middle of a
        gait cycle, and at a moment that does not depend on message latency as
        long as the update arrives within the stride it was computed in. A later
        call replaces a set still pending.

        Returns
        -------
        accepted : bool
            True if ``new`` is in bounds and now pending.
        reason : str or None
            Why it was refused (phase, parameter, value and range), None if accepted.
        """
        reason = new.violation(self._holder.bounds)
        if reason is not None:
            self._holder.refused_updates += 1
            return False, reason
        self._pending = new
        return True, None

    def _apply_pending(self) -> None:
        """Called on entry to STF: put a queued impedance set in force."""
        if self._pending is not None:
            self._holder.set_impedance(self._pending)
            self._pending = None

    def _accept(self, sample: SensorSample) -> bool:
        """Validate ``sample``; on refusal count it and set the held torque."""
        if sample_is_usable(sample, self._last_t):
            self._last_t = sample.t
            self._bad_run = 0
            return True
        self.rejected_samples += 1
        self._bad_run += 1
        if self._bad_run > self._hold:
            self._torque = 0.0
        return False


class FsmImpedanceController(ImpedanceControllerBase):
    """Four-phase FSM impedance controller (STF, STE, SWF, SWE).

    Parameters
    ----------
    config : ControllerConfig, optional
        Controller configuration; the packaged ``config/controller.yaml`` if omitted.
    body_weight_n : float
        Subject's body weight [N].
    detector : TransitionDetector, optional
        Transition detector; the one ``config.detector`` names if omitted.

    Notes
    -----
    The FSM starts in the phase its first valid sample gives
    (:func:`phase_from_sensors`): STF for a user standing on the prosthesis,
    SWF for the plant's fresh trial, which starts at the swing peak; or in
    the phase :meth:`join` names. Until that sample :attr:`phase` reads STF.
    The stride counter counts SWE -> STF transitions, i.e. completed gait
    cycles; a restart from safe mode starts a cycle but completes none.
    """

    def __init__(
        self,
        config: ControllerConfig | None = None,
        *,
        body_weight_n: float,
        detector: TransitionDetector | None = None,
    ) -> None:
        config = load_controller_config() if config is None else config
        super().__init__(
            config.impedance.to_set(),
            config.impedance_bounds.to_bounds(),
            config.torque_limit_nm,
            config.hold_rejected_samples,
        )
        self.config = config
        self.detector = make_detector(config) if detector is None else detector
        self.context = PhaseContext.from_timing(body_weight_n, config.timing)
        self._safe_impedance = config.safe_impedance.to_impedance()
        self._timeout = config.timeout_s
        self._events: deque[GaitEvent] = deque(maxlen=config.event_queue_size)
        self._faults: deque[FaultEvent] = deque(maxlen=config.event_queue_size)
        self._body_weight_n = body_weight_n
        self._phase: Phase | None = Phase.STF
        self._phase_from_first_sample = True  # until join() names the phase
        self._phase_start: float | None = None  # set by the first valid sample
        self._safe_stage = Phase.STE  # in safe mode: the phase whose end is awaited
        self.last_decision: TransitionDecision | None = None
        self.strides = 0
        self.timeouts = 0
        self.sensor_faults = 0

    @property
    def phase(self) -> Phase | None:
        """The phase in force; None in safe mode."""
        return self._phase

    @property
    def safe_mode(self) -> bool:
        return self._phase is None

    @property
    def time_in_phase(self) -> float:
        """Time [s] since the current phase (or safe-mode stage) began, at the last valid sample."""
        if self._last_t is None or self._phase_start is None:
            return 0.0
        return self._last_t - self._phase_start

    def join(self, phase: Phase) -> None:
        """Start in ``phase`` instead of the first sample's (before the first sample)."""
        if self._last_t is not None:
            raise RuntimeError("join() is for a controller that has had no sample yet")
        self._phase = phase
        self._phase_from_first_sample = False

    def drain_events(self) -> list[GaitEvent]:
        """All gait events since the last call, oldest first."""
        events = list(self._events)
        self._events.clear()
        return events

    def drain_faults(self) -> list[FaultEvent]:
        """All fault events since the last call, oldest first."""
        faults = list(self._faults)
        self._faults.clear()
        return faults

    def step(self, sample: SensorSample) -> float:
        """Advance by one sample and return the knee torque command [Nm].

        Parameters
        ----------
        sample : SensorSample
            Angle [rad], velocity [rad/s], load [N] at time ``sample.t`` [s].

        Returns
        -------
        float
            Torque [Nm], flexion positive, within +-``torque_limit_nm``; finite
            even when the sample is rejected.
        """
        if not self._accept(sample):
            if self._bad_run == self._hold + 1:
                self.sensor_faults += 1
                self._fault("sensor", f"{self._bad_run} unusable samples in a row; torque 0 Nm")
            return self._torque
        t = sample.t
        if self._phase_start is None:
            self._phase_start = t
            if self._phase_from_first_sample:
                self._phase = phase_from_sensors(sample, self._body_weight_n)
        time_in_phase = t - self._phase_start
        phase = self._phase
        if phase is None:
            self._step_safe(sample, time_in_phase)
        else:
            decision = self.detector.check(phase, sample, time_in_phase, self.context)
            self.last_decision = decision
            if decision.fires:
                self._transition(t, phase, phase.next(), decision)
            elif time_in_phase > self._timeout:
                self._enter_safe_mode(t, phase)
        if self._phase is None:
            tau = impedance_torque(
                self._safe_impedance, sample.knee_angle, sample.knee_velocity, self.torque_limit_nm
            )
        else:
            tau = self._holder.torque(self._phase, sample.knee_angle, sample.knee_velocity)
        self._torque = tau
        return tau

    def _transition(
        self, t: float, old: Phase | None, new: Phase, decision: TransitionDecision
    ) -> None:
        if old is not None:
            self.context.record(old, t - self._phase_start)
            if new is Phase.STF:
                self.strides += 1
        self._events.append(
            GaitEvent(
                t, old, new, decision.belief, decision.conflict, decision.sources(), self.strides
            )
        )
        self._phase = new
        self._phase_start = t
        if new is Phase.STF:
            self._apply_pending()

    def _enter_safe_mode(self, t: float, phase: Phase) -> None:
        self.timeouts += 1
        self._fault(
            "timeout",
            f"no transition out of {phase.name} for {t - self._phase_start:.2f} s; safe mode",
        )
        self._phase = None
        self._safe_stage = Phase.STE
        self._phase_start = t

    def _step_safe(self, sample: SensorSample, time_in_stage: float) -> None:
        """Wait for toe-off evidence, then heel-strike evidence, then restart in STF."""
        decision = self.detector.check(self._safe_stage, sample, time_in_stage, self.context)
        self.last_decision = decision
        if not decision.fires:
            return
        if self._safe_stage is Phase.STE:
            self._safe_stage = Phase.SWE
            self._phase_start = sample.t
        else:
            self._transition(sample.t, None, Phase.STF, decision)

    def _fault(self, kind: str, message: str) -> None:
        t = self._last_t if self._last_t is not None else math.nan
        self._faults.append(FaultEvent(t, kind, self._phase, message))
