"""The impedance-update loop of the PICE tuner (seed Section II-B, IV-A/B, Fig. 1 red loop).

:class:`ImpedanceUpdateLoop` turns the stream of per-stride features into
impedance updates, for all four FSM phases in parallel:

1. :meth:`~ImpedanceUpdateLoop.on_stride` collects strides. The first
   ``settle_strides`` strides after an update (and after start-up, a
   transient too) are skipped: a new set is queued
   with ``FsmImpedanceController.queue_impedance`` and takes effect at the next
   heel strike, so the stride that is already running when an update is made
   ran under the old impedance. Then ``window_strides`` (4) strides form a
   window; only the valid ones are averaged (invalid ones are counted with
   their reason). A window with fewer than ``min_valid_strides`` valid strides
   is discarded and counted, so a NaN feature never becomes a state. A full
   window yields an :class:`UpdateRequest`: the averaged features P, D, the
   scaled state per phase x = [(P - P_d) / 8 deg, (D - D_d) / 0.24], the
   transition samples this window completes, and whether the safety range was
   left.
2. Someone picks actions (the policy bank; :func:`serve_update`).
3. :meth:`~ImpedanceUpdateLoop.complete` clips the normalised actions to
   U = [-1, 1]^3, computes the stage costs g = x' R_s x + u' R_a u, converts
   the actions to physical increments (``action_step`` per phase), adds them
   and clips to the controller's bounds. If any phase's peak error is outside
   +-``safety_peak_error_deg``, all twelve parameters go back to the trial's
   initial (known safe) impedance instead, and the reset is logged and counted.
   Success bookkeeping: a phase succeeds when its errors were in the target set
   (+-1.5 deg, +-3 % of the cycle) in ``success_required`` (8) of the last
   ``success_window`` (10) updates; the trial succeeds when all four phases do;
   it is finished at success or after ``max_updates`` (135) updates (or when
   its start proves unsafe, below).

Failure handling (not in the seed, which never meets these cases)
-----------------------------------------------------------------
- A phase that disappears from most strides of a window (more than half of
  them lack it: a tuned impedance that, say, leaves no STE) is a safety event
  like a peak error out of range: the request comes with ``reset`` set and
  the reason, NaN features for what could not be measured and no samples;
  it is counted in ``counters.missing_phase_resets`` (and ``resets``). Before,
  such windows were only discarded, and the trial ran on to the time guard
  (issue 23: 522 discarded windows).
- A safety event measured under the trial's initial impedance (the first
  window, or the first after a reset) means the "known safe" start is not
  safe for this person: resetting to it would repeat for ever (issue 23: 135
  resets, nothing learned). The trial ends there with ``end_reason``
  ``"infeasible"`` and a message naming the phase and the error.
- Every finished trial states why: :data:`END_REASONS` (``success``, ``cap``,
  ``infeasible`` here; the drivers add ``fall`` and ``guard``).

Transition samples
------------------
Update k measures x_k and applies u_k. The sample of phase p
(x_(k-1), u_(k-1), g_(k-1), x_k) is completed by the window of update k and
travels in request k (and result k). At a safety reset the action of that
update is not applied (u is reported as 0), so the transition that starts
there is no consequence of any action and no sample is made from it.
The sample's u, and its stage cost, are the action that took effect: a step
into a bound (STF theta_e sits on its 0 deg bound at the default impedance)
changes nothing, and a sample that recorded the asked-for action would teach
the Q function that this action does nothing.

Order of one update (:func:`serve_update`, mirrored by the ROS policy server)
-----------------------------------------------------------------------------
::

    request = loop.on_stride(stride)          # a window closed
    for phase, sample in request.samples:     # 1. feed the completed transitions
        bank.record(phase, sample, reset=request.reset)   # (may update a policy)
    u = [bank.act(p, request.x[p]) for p in range(4)]     # 2. behaviour actions
    result = loop.complete(request, u)        # 3. clip, cost, increments, reset, success
    controller.queue_impedance(ImpedanceSet.from_array(result.impedance))

Recording before acting means an update of phase p's policy, triggered by the
15th sample of a batch, already chooses the action of the same update. No
rclpy and no plant import here.
"""

from __future__ import annotations

import logging
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np
from knee_fsm_ic.features import StrideFeatures, Targets, average_features
from knee_fsm_ic.impedance import ImpedanceBounds, ImpedanceSet, PhaseImpedance
from kneesim_core.phases import IMPEDANCE_SHAPE, N_PHASES, PHASE_NAMES, STATE_DIM
from numpy.typing import ArrayLike

from pice_tuner.config import TunerConfig
from pice_tuner.pice import stage_cost
from pice_tuner.samples import Sample

if TYPE_CHECKING:
    from pice_tuner.pice import OnlineEvent

logger = logging.getLogger(__name__)

# Why a trial ended: all phases succeeded; the update cap; a safety event under the initial
# impedance; the person fell; the simulated-time guard (no complete window any more).
END_REASONS = ("success", "cap", "infeasible", "fall", "guard")


@dataclass(frozen=True)
class UpdateRequest:
    """A window of strides is complete; the loop needs one action per phase.

    Attributes
    ----------
    index : int
        Update number, 0-based.
    t : float
        Time [s] of the heel strike that closed the window's last stride.
    P : ndarray, shape (4,)
        Averaged angle features [deg] (STF, STE, SWF, SWE).
    D : ndarray, shape (4,)
        Averaged duration features [fraction of the gait cycle].
    x : ndarray, shape (4, 2)
        Scaled state per phase [peak error / 8 deg, duration error / 0.24].
    n_valid : int
        Valid strides averaged.
    reset : bool
        True if a peak error is outside the safety range: :meth:`ImpedanceUpdateLoop.complete`
        will reset the impedance whatever the actions.
    samples : tuple of (int, Sample)
        (phase, transition sample) completed by this window; empty for the first
        update, after a reset and for a window with a missing phase.
    reset_reason : str
        Why ``reset`` is set (a peak error out of range, or a phase missing
        from most strides); "" if it is not.
    """

    index: int
    t: float
    P: np.ndarray
    D: np.ndarray
    x: np.ndarray
    n_valid: int
    reset: bool = False
    samples: tuple[tuple[int, Sample], ...] = ()
    reset_reason: str = ""


@dataclass(frozen=True)
class UpdateResult:
    """What one impedance update did.

    Attributes
    ----------
    index, t, P, D, x
        As in the :class:`UpdateRequest`.
    u : ndarray, shape (4, 3)
        Normalised actions [dK, d theta_e, dC] that took effect: clipped to U,
        and where the controller's bounds clipped an increment, the part that
        was applied (zeros at a reset).
    cost : ndarray, shape (4,)
        Stage costs g(x, u) per phase.
    impedance : ndarray, shape (4, 3)
        The new impedance [K Nm/deg, theta_e deg, C Nms/deg], to be queued.
    reset : bool
        Safety reset to the trial's initial impedance.
    phase_success : ndarray of bool, shape (4,)
        In the target set in ``success_required`` of the last ``success_window`` updates.
    success : bool
        The trial succeeded (all four phases).
    finished : bool
        Success, the update cap reached, or an unsafe start (see ``end_reason``).
    samples : list of (int, Sample)
        Transition samples completed by this update (those of the request).
    errors : ndarray, shape (4, 2)
        [P - P_d deg, D - D_d fraction] per phase.
    in_target : ndarray of bool, shape (4,)
        Errors inside the target set at this update.
    phase_succeeded : ndarray of bool, shape (4,)
        The phase has succeeded at this or an earlier update.
    bound_clips : int
        Impedance components clipped to the controller's bounds by this update.
    reset_reason : str
        Why the update was a safety reset ("" if it was not).
    end_reason : str
        One of :data:`END_REASONS` if this update finished the trial, else "".
    end_message : str
        The end in words, with what was measured ("" while the trial runs).
    """

    index: int
    t: float
    P: np.ndarray
    D: np.ndarray
    x: np.ndarray
    u: np.ndarray
    cost: np.ndarray
    impedance: np.ndarray
    reset: bool
    phase_success: np.ndarray
    success: bool
    finished: bool
    samples: list[tuple[int, Sample]]
    errors: np.ndarray = field(default_factory=lambda: np.full((N_PHASES, STATE_DIM), np.nan))
    in_target: np.ndarray = field(default_factory=lambda: np.zeros(N_PHASES, bool))
    phase_succeeded: np.ndarray = field(default_factory=lambda: np.zeros(N_PHASES, bool))
    bound_clips: int = 0
    reset_reason: str = ""
    end_reason: str = ""
    end_message: str = ""


@dataclass
class LoopCounters:
    """What the loop refused or skipped, for logs and tests."""

    strides: int = 0  # strides offered to on_stride
    settle_skipped: int = 0  # skipped after an update (ran partly under the old impedance)
    while_pending: int = 0  # arrived while a request waited for actions (not averaged)
    after_finish: int = 0  # arrived after the trial finished
    invalid: int = 0  # invalid strides inside windows (not averaged)
    invalid_reasons: Counter[str] = field(default_factory=Counter)
    windows_discarded: int = 0  # windows with too few valid strides
    nonfinite_actions: int = 0  # action rows replaced by 0 (no change)
    bound_clips: int = 0  # impedance components clipped to the bounds
    resets: int = 0  # safety resets (both kinds)
    missing_phase_resets: int = 0  # safety resets because a phase was missing from most strides


class ImpedanceUpdateLoop:
    """Every ``window_strides`` gait cycles: average features, ask for actions, update impedance.

    Parameters
    ----------
    config : TunerConfig
        Scaling, costs, cadence, target set, safety range, success rule and cap.
    targets : Targets
        P_d [deg] and D_d [fraction] of the task.
    initial : ImpedanceSet
        The trial's initial impedance, known to be safe; restored at a safety reset.
    bounds : ImpedanceBounds
        The controller's admissible ranges; updated values are clipped into them.

    Raises
    ------
    ValueError
        If ``initial`` lies outside ``bounds``.
    """

    def __init__(
        self, config: TunerConfig, targets: Targets, initial: ImpedanceSet, bounds: ImpedanceBounds
    ) -> None:
        reason = initial.violation(bounds)
        if reason is not None:
            raise ValueError(f"initial impedance outside the bounds: {reason}")
        self.config = config
        self.targets = targets
        self.bounds = bounds
        self.initial = initial
        self.counters = LoopCounters()
        self.reset_log: list[tuple[int, float, str]] = []  # (update index, t [s], why)
        self._pice = config.pice_config()
        self._R_s, self._R_a = self._pice.cost_matrices()
        self._scale = config.state_scale
        self._step = config.action_step
        self._impedance = initial.as_array()
        self._window: list[StrideFeatures] = []
        # The first strides after start-up are a transient, like those after an update.
        self._settle = config.loop.settle_strides
        self._pending: UpdateRequest | None = None
        self._previous: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # x, u, g
        self._history: deque[np.ndarray] = deque(maxlen=config.loop.success_window)
        self._succeeded = np.zeros(N_PHASES, bool)
        self._updates = 0
        self._finished = False
        self._under_initial = True  # the impedance in force is the trial's initial one
        self.end_reason = ""
        self.end_message = ""

    @property
    def impedance(self) -> ImpedanceSet:
        """The set last requested (the initial set before the first update)."""
        return ImpedanceSet.from_array(self._impedance)

    @property
    def updates(self) -> int:
        """Completed updates."""
        return self._updates

    @property
    def finished(self) -> bool:
        """The trial succeeded, reached the update cap or was refused as infeasible."""
        return self._finished

    @property
    def pending(self) -> UpdateRequest | None:
        """The request waiting for :meth:`complete`, if any."""
        return self._pending

    def on_stride(self, stride: StrideFeatures) -> UpdateRequest | None:
        """Take one stride's features; return a request when a window is complete.

        Strides that arrive while a request is pending or after the trial has
        finished are counted and ignored.
        """
        c = self.counters
        c.strides += 1
        if self._finished:
            c.after_finish += 1
            return None
        if self._pending is not None:
            c.while_pending += 1
            return None
        if self._settle > 0:
            self._settle -= 1
            c.settle_skipped += 1
            return None
        if not stride.valid:
            c.invalid += 1
            c.invalid_reasons[stride.reason or "invalid"] += 1
        self._window.append(stride)
        if len(self._window) < self.config.loop.window_strides:
            return None
        P, D, n_valid = average_features(self._window)
        missing = _missing_phases(self._window)
        self._window.clear()
        t = stride.t_start + stride.duration_s
        if missing:
            # Not measurable, so no state and no sample; a safety event all the same.
            c.missing_phase_resets += 1
            if n_valid < self.config.loop.min_valid_strides:
                P, D = np.full(N_PHASES, np.nan), np.full(N_PHASES, np.nan)  # too few to average
            x = self.targets.errors(P, D) / self._scale
            self._pending = UpdateRequest(index=self._updates, t=t, P=P, D=D, x=x, n_valid=n_valid,
                                          reset=True, reset_reason=missing)
            return self._pending
        if n_valid < self.config.loop.min_valid_strides or not (
            np.isfinite(P).all() and np.isfinite(D).all()
        ):
            c.windows_discarded += 1
            logger.warning("update %d: window discarded, %d of %d strides valid",
                           self._updates, n_valid, self.config.loop.window_strides)
            return None
        errors = self.targets.errors(P, D)
        x = errors / self._scale
        safety = self.config.loop.safety_peak_error_deg
        reset = bool(np.any(np.abs(errors[:, 0]) > safety))
        reset_reason = ""
        if reset:
            worst = int(np.argmax(np.abs(errors[:, 0])))
            reset_reason = (f"peak error {errors[worst, 0]:+.2f} deg in phase {worst} "
                            f"({PHASE_NAMES[worst]}) outside +-{safety:g} deg")
        samples: tuple[tuple[int, Sample], ...] = ()
        if self._previous is not None:
            x_prev, u_prev, g_prev = self._previous
            samples = tuple(
                (p, Sample(p, x_prev[p].copy(), u_prev[p].copy(), float(g_prev[p]), x[p].copy()))
                for p in range(N_PHASES)
            )
        self._pending = UpdateRequest(
            index=self._updates, t=t, P=P, D=D, x=x,
            n_valid=n_valid, reset=reset, samples=samples, reset_reason=reset_reason,
        )
        return self._pending

    def complete(self, request: UpdateRequest, actions: ArrayLike) -> UpdateResult:
        """Apply one normalised action per phase to the pending request.

        Parameters
        ----------
        request : UpdateRequest
            The request :meth:`on_stride` returned last.
        actions : array_like, shape (4, 3)
            Normalised [dK, d theta_e, dC] per phase; clipped to U. A row with a
            non-finite value is replaced by zeros (no change) and counted, except at
            a safety reset, where no action is applied.

        Returns
        -------
        UpdateResult

        Raises
        ------
        ValueError
            If ``request`` is not the pending request, or ``actions`` has the wrong shape.
        """
        if self._pending is None or request is not self._pending:
            raise ValueError(f"update {request.index} is not the pending request")
        u = np.array(actions, dtype=float)
        if u.shape != IMPEDANCE_SHAPE:
            raise ValueError(f"actions must have shape {IMPEDANCE_SHAPE}, got {u.shape}")
        bad = ~np.isfinite(u).all(axis=1)
        if request.reset:
            u[bad] = 0.0  # not applied anyway; a missing phase has no state to act on
        elif bad.any():
            self.counters.nonfinite_actions += int(bad.sum())
            logger.warning("update %d: non-finite action for phase(s) %s, using 0",
                           request.index, np.flatnonzero(bad).tolist())
            u[bad] = 0.0
        u = np.clip(u, self._pice.action_low, self._pice.action_high)
        errors = request.x * self._scale
        clips = 0
        end_reason = end_message = ""
        if request.reset:
            u = np.zeros_like(u)
            impedance = self.initial.as_array()
            self.counters.resets += 1
            why = request.reset_reason
            self.reset_log.append((request.index, request.t, why))
            if self._under_initial:
                end_reason = "infeasible"
                end_message = (f"the initial impedance is not safe for this subject: {why}, "
                               f"measured in the window of update {request.index} under it; "
                               "resetting to it would repeat for ever")
                logger.error("update %d: %s", request.index, end_message)
            else:
                logger.warning("update %d: safety reset to the initial impedance: %s",
                               request.index, why)
        else:
            impedance, u, clips = self._increment(u)
        cost = stage_cost(request.x, u, self._R_s, self._R_a)
        self._previous = None if request.reset else (request.x, u, cost)
        loop = self.config.loop
        in_target = (np.abs(errors[:, 0]) <= loop.tolerance_peak_deg) & (
            np.abs(errors[:, 1]) <= loop.tolerance_duration_fraction
        )
        self._history.append(in_target)
        if len(self._history) == loop.success_window:
            phase_success = np.sum(self._history, axis=0) >= loop.success_required
        else:
            phase_success = np.zeros(N_PHASES, bool)
        self._succeeded |= phase_success
        success = bool(self._succeeded.all() if loop.latch_phase_success else phase_success.all())
        self._updates += 1
        if not end_reason and success:
            end_reason = "success"
            end_message = (f"all four phases in the target set in {loop.success_required} of "
                           f"{loop.success_window} updates, after {self._updates} updates")
        elif not end_reason and self._updates >= loop.max_updates:
            end_reason = "cap"
            done = [PHASE_NAMES[p] for p in np.flatnonzero(self._succeeded)]
            end_message = (f"update cap of {loop.max_updates} reached without success "
                           f"(phases succeeded: {', '.join(done) or 'none'}; "
                           f"{self.counters.resets} safety resets)")
        self._finished = bool(end_reason)
        self.end_reason, self.end_message = end_reason, end_message
        self._impedance = impedance
        self._under_initial = bool(np.array_equal(impedance, self.initial.as_array()))
        self._settle = loop.settle_strides
        self._pending = None
        return UpdateResult(
            index=request.index, t=request.t, P=request.P, D=request.D, x=request.x, u=u,
            cost=cost, impedance=impedance.copy(), reset=request.reset,
            phase_success=phase_success, success=success, finished=self._finished,
            samples=list(request.samples), errors=errors, in_target=in_target,
            phase_succeeded=self._succeeded.copy(), bound_clips=clips,
            reset_reason=request.reset_reason, end_reason=end_reason, end_message=end_message,
        )

    def _increment(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
        """Current impedance plus the physical increments, clipped to the bounds.

        Returns the new impedance, the normalised action that took effect (``u``
        where nothing was clipped, the part of it the bound allowed where
        something was) and the number of clipped components.
        """
        raw = self._impedance + u * self._step
        clipped = np.array([
            self.bounds.clip(PhaseImpedance(*map(float, row))).as_array() for row in raw
        ])
        hit = clipped != raw
        applied = np.where(hit, (clipped - self._impedance) / self._step, u)
        clips = int(np.count_nonzero(hit))
        self.counters.bound_clips += clips
        return clipped, applied, clips


def _missing_phases(window: list[StrideFeatures]) -> str:
    """The phases missing from more than half of the window's strides, in words ("" if none)."""
    # The tracker's reason names them: "missing phase(s): STE, SWF" (knee_fsm_ic.features).
    prefix = "missing phase(s): "
    counts = Counter(
        PHASE_NAMES.index(name) for s in window if not s.valid and (s.reason or "").startswith(prefix)
        for name in s.reason.removeprefix(prefix).split(", ") if name in PHASE_NAMES
    )
    missing = [p for p in range(N_PHASES) if counts[p] > len(window) / 2]
    return "; ".join(f"phase {p} ({PHASE_NAMES[p]}) missing in {counts[p]} of {len(window)} strides"
                     for p in missing)


class ActionSource(Protocol):
    """What :func:`serve_update` needs from a policy bank."""

    def record(self, phase: int, sample: Sample, reset: bool = False) -> OnlineEvent | None: ...

    def act(self, phase: int, x: np.ndarray) -> np.ndarray: ...


def serve_update(
    bank: ActionSource, loop: ImpedanceUpdateLoop, request: UpdateRequest
) -> tuple[UpdateResult, list[tuple[int, OnlineEvent]]]:
    """One update in the documented order: record the completed samples, act, complete.

    Returns
    -------
    result : UpdateResult
    events : list of (phase, OnlineEvent)
        Policy updates, early stops and re-activations the samples triggered.
    """
    events = []
    for phase, sample in request.samples:
        event = bank.record(phase, sample, reset=request.reset)
        if event is not None:
            events.append((phase, event))
    # A phase that could not be measured has no state to act on (its update is a reset).
    actions = np.array([bank.act(p, request.x[p]) if np.isfinite(request.x[p]).all() else np.zeros(3)
                        for p in range(N_PHASES)])
    return loop.complete(request, actions), events
