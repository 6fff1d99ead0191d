"""PICE tuning trials in process: plant, controller, features, update loop and policies in one loop.

The fast path of the tuner: the same objects the ROS nodes wrap, stepped at
full speed by :mod:`kneesim.sim.closed_loop`. Per 1 ms sample::

    sample = plant.step(torque)
    torque = controller.step(sample)                       # FSM (or ground-truth phases)
    stride = tracker.update(t, angle_deg, controller.phase)
    request = loop.on_stride(stride)                       # every 1 + 4 strides
    result, events = serve_update(bank, loop, request)     # record -> act -> complete
    controller.queue_impedance(result.impedance)           # in force at the next heel strike

(the order of :func:`pice_tuner.update_loop.serve_update`). A trial ends at
success, at the update cap, when a safety event under the initial impedance
shows that it is not safe (``infeasible``), when the person falls, or when the
simulated time passes a guard (no complete windows, e.g. a controller stuck in
safe mode); :attr:`TrialResult.end_reason` says which
(:data:`pice_tuner.update_loop.END_REASONS`), :attr:`TrialResult.end_message`
says it in words with what was measured.

Initial impedance (:func:`random_feasible_impedance`): drawn uniformly from
:meth:`knee_fsm_ic.settings.ControllerConfig.initial_ranges`
(the ``initial_impedance_spread`` around the ``impedance`` of controller.yaml), then
walked for a few strides with the trial's
controller and accepted only if the person does not fall, enough strides are
valid and every peak error is inside the safety range with a margin (a
start outside it would reset at every update). This is the seed's "randomly
selected, but feasible for walking", checked by simulation instead of by an
experimenter.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from gait_sim.person import ReactiveGains
from gait_sim.subject import load_subject
from knee_fsm_ic.controller_kinds import Controller
from knee_fsm_ic.features import (
    StrideFeatures,
    Targets,
    average_features,
    load_targets,
)
from knee_fsm_ic.impedance import PHASE_NAMES, ImpedanceSet
from knee_fsm_ic.settings import load_controller_config
from kneesim_core.phases import N_PHASES
from pice_tuner.config import TunerConfig, load_tuner_config
from pice_tuner.pice import OnlineEvent
from pice_tuner.policy_bank import PolicyBank
from pice_tuner.samples import SampleSet
from pice_tuner.update_loop import ImpedanceUpdateLoop, LoopCounters, UpdateResult, serve_update

from kneesim.sim import closed_loop

Detector = Controller  # the phase source of a trial: an FSM detector or the ground truth


@dataclass
class TrialResult:
    """One tuning trial.

    Attributes
    ----------
    subject, task, seed, detector
        What ran.
    initial_impedance : ndarray, shape (4, 3)
    updates : list of UpdateResult
        One per impedance update, in order.
    events : list of (int, int, OnlineEvent)
        (update index, phase, event) of every policy update, early stop, re-activation.
    success : bool
        All four phases succeeded within the cap.
    fell_at : float or None
        Simulated time of a fall [s].
    sim_time_s, wall_time_s : float
        Simulated and wall-clock duration [s].
    counters : LoopCounters
        Strides skipped, invalid, discarded windows, resets.
    timeouts : int
        Safe-mode entries of the FSM controller (0 for the reference).
    end_reason : str
        Why the trial ended: success, cap, infeasible, fall or guard.
    end_message : str
        The end in words, with what was measured.
    """

    subject: str
    task: str
    seed: int
    detector: str
    initial_impedance: np.ndarray
    updates: list[UpdateResult] = field(default_factory=list)
    events: list[tuple[int, int, OnlineEvent]] = field(default_factory=list)
    success: bool = False
    fell_at: float | None = None
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    counters: LoopCounters = field(default_factory=LoopCounters)
    timeouts: int = 0
    end_reason: str = ""
    end_message: str = ""

    @property
    def n_updates(self) -> int:
        """Impedance updates made (to success if :attr:`success`)."""
        return len(self.updates)

    @property
    def resets(self) -> int:
        """Safety resets."""
        return sum(r.reset for r in self.updates)

    @property
    def updated_phases(self) -> list[int]:
        """Phases whose policy was updated online."""
        return sorted({p for _, p, e in self.events if e.kind == "update"})

    def samples(self, meta: dict | None = None) -> SampleSet:
        """The transition samples of the trial (the ``pice-samples/1`` layout)."""
        records = [s for r in self.updates for _, s in r.samples]
        return SampleSet.from_samples(records, meta)


def run_trial(
    subject: str,
    task: str,
    seed: int,
    bank: PolicyBank,
    initial_impedance: np.ndarray | ImpedanceSet,
    max_updates: int = 135,
    detector: Detector = "reference",
    progress: Callable[[UpdateResult, list[tuple[int, OnlineEvent]]], None] | None = None,
    config: TunerConfig | None = None,
    targets: Targets | None = None,
) -> TrialResult:
    """One tuning trial: online PICE adjusts the impedance until success or the cap.

    Parameters
    ----------
    subject, task : str
        Virtual subject (AB1, AB2, TF1, TF2 or a YAML path) and task.
    seed : int
        Seed of the plant (stride variability, noise). The bank carries its own seed.
    bank : PolicyBank
        The four policies; updated in place by online learning.
    initial_impedance : ndarray (4, 3) or ImpedanceSet
        The trial's initial impedance, restored at safety resets.
    max_updates : int
        Cap on impedance updates (the seed's 135).
    detector : {"ds", "threshold", "reference"}
        Phase source: the FSM controller with the Dempster-Shafer or threshold
        detector, or ground-truth phases (``GroundTruthPhaseController``).
    progress : callable, optional
        Called after every update with the result and the policy events.
    config : TunerConfig, optional
        Default: the packaged ``config/tuner.yaml``; ``max_updates`` overrides its cap.
    targets : Targets, optional
        Default: the task's packaged targets (``knee_fsm_ic/config/targets.yaml``).
    """
    config = config or load_tuner_config()
    config = config.model_copy(
        update={"loop": config.loop.model_copy(update={"max_updates": max_updates})}
    )
    initial = (initial_impedance if isinstance(initial_impedance, ImpedanceSet)
               else ImpedanceSet.from_array(initial_impedance))
    plant, controller = closed_loop.start(subject, task, seed=seed, controller=detector, impedance=initial)
    targets = targets or load_targets(task)
    loop = ImpedanceUpdateLoop(config, targets, initial, controller.bounds)
    trial = TrialResult(subject, task, seed, detector, initial.as_array(), counters=loop.counters)

    def on_stride(stride: StrideFeatures) -> bool:
        request = loop.on_stride(stride)
        if request is None:
            return False
        result, events = serve_update(bank, loop, request)
        controller.queue_impedance(ImpedanceSet.from_array(result.impedance))
        trial.updates.append(result)
        trial.events.extend((result.index, p, e) for p, e in events)
        if progress is not None:
            progress(result, events)
        return result.finished

    # Guard: every update needs window + settle strides of at most ~2.5 s each.
    strides = config.loop.window_strides + config.loop.settle_strides
    guard_s = 10.0 + 2.5 * strides * max_updates * 2
    t0 = time.perf_counter()
    try:
        trial.fell_at = closed_loop.run(plant, controller, guard_s, on_stride=on_stride)
        trial.sim_time_s = plant.truth.t
    finally:
        plant.close()
    trial.wall_time_s = time.perf_counter() - t0
    trial.success = bool(trial.updates) and trial.updates[-1].success
    trial.timeouts = getattr(controller, "timeouts", 0)
    trial.end_reason, trial.end_message = _end_of(trial, loop, guard_s)
    return trial


def _end_of(trial: TrialResult, loop: ImpedanceUpdateLoop, guard_s: float) -> tuple[str, str]:
    """Why the trial ended: the loop's reason, else a fall, else the time guard."""
    if loop.finished:
        return loop.end_reason, loop.end_message
    n = trial.n_updates
    if trial.fell_at is not None:
        return "fall", f"the subject fell at t = {trial.fell_at:.2f} s after {n} updates"
    c = loop.counters
    reasons = ", ".join(f"{why} x{k}" for why, k in c.invalid_reasons.most_common(3)) or "none"
    return "guard", (f"simulated-time guard of {guard_s:.0f} s reached after {n} updates: "
                     f"{c.windows_discarded} windows discarded, {c.invalid} invalid strides "
                     f"(most common: {reasons}), {trial.timeouts} safe-mode entries")


class NoFeasibleImpedanceError(RuntimeError):
    """No random candidate was feasible; the message says why, ``checks`` holds every candidate."""

    def __init__(self, message: str, checks: list[FeasibilityCheck]) -> None:
        super().__init__(message)
        self.checks = checks


@dataclass(frozen=True)
class FeasibilityCheck:
    """Why a candidate initial impedance was accepted or refused.

    Attributes
    ----------
    impedance : ndarray, shape (4, 3)
    accepted : bool
    errors : ndarray, shape (4, 2)
        Mean [peak error deg, duration error fraction] over the checked strides.
    reason : str or None
        Why it was refused.
    """

    impedance: np.ndarray
    accepted: bool
    errors: np.ndarray
    reason: str | None


def check_feasible(
    subject: str,
    task: str,
    impedance: np.ndarray,
    seed: int = 0,
    detector: Detector = "reference",
    strides: int = 30,
    margin: float = 0.75,
    config: TunerConfig | None = None,
    targets_path: str | None = None,
    person: str = "scripted",
    reactive_gains: ReactiveGains | None = None,
) -> FeasibilityCheck:
    """Walk ``impedance`` for 2 + ``strides`` strides; feasible if no fall and peak errors are safe.

    The first two strides (start-up transient) are not judged. Feasible means:
    no fall, at least ``strides - 1`` valid strides, and every mean peak error
    within ``margin`` times the safety range. 30 strides (about 40 s) because
    marginal impedances of this plant fall only after 10-30 s (measured: one
    passed 15 strides and fell at 26.6 s). The peak errors are judged first on
    6 strides, and a candidate that already fails then is refused without
    walking the rest. ``person`` and ``reactive_gains``: the plant's person and its gains
    (:func:`kneesim.sim.closed_loop.start`).
    """
    config = config or load_tuner_config()
    targets = load_targets(task, targets_path)
    limit = margin * config.loop.safety_peak_error_deg
    first = min(6, strides)
    collected: list[StrideFeatures] = []

    def unsafe() -> str | None:
        P, D, n_valid = average_features(collected[2:])
        if n_valid < len(collected[2:]) - 1:
            return f"only {n_valid} of {len(collected[2:])} strides valid"
        errors = targets.errors(P, D)
        if np.any(np.abs(errors[:, 0]) > limit):
            worst = int(np.argmax(np.abs(errors[:, 0])))
            return (f"peak error {errors[worst, 0]:+.1f} deg in phase {worst} ({PHASE_NAMES[worst]}) "
                    f"beyond +-{limit:.1f} deg")
        return None

    def on_stride(stride: StrideFeatures) -> bool:
        collected.append(stride)
        n = len(collected) - 2
        return n >= strides or (n == first and unsafe() is not None)

    plant, controller = closed_loop.start(subject, task, seed=seed, controller=detector,
                                          impedance=ImpedanceSet.from_array(impedance), person=person,
                                          reactive_gains=reactive_gains)
    try:
        fell = closed_loop.run(plant, controller, 3.0 * (strides + 2) + 5.0, on_stride=on_stride)
    finally:
        plant.close()
    P, D, _ = average_features(collected[2:])
    errors = targets.errors(P, D)
    reason = f"fell at {fell:.2f} s ({plant.fall_reason})" if fell is not None else unsafe()
    if reason is None and len(collected) - 2 < strides:
        reason = f"only {len(collected) - 2} strides in {3.0 * (strides + 2) + 5.0:.0f} s"
    return FeasibilityCheck(np.asarray(impedance, float), reason is None, errors, reason)


def random_feasible_impedance(
    subject: str,
    task: str,
    seed: int,
    detector: Detector = "reference",
    max_tries: int = 30,
    ranges: np.ndarray | None = None,
    config: TunerConfig | None = None,
    targets_path: str | None = None,
    person: str = "scripted",
    reactive_gains: ReactiveGains | None = None,
    margin: float = 0.75,
) -> tuple[np.ndarray, list[FeasibilityCheck]]:
    """A seeded random initial impedance that walks and starts inside the safety range.

    Draws ``uniform(ranges[0], ranges[1])`` with ``numpy.random.default_rng([seed, 7])``
    (``ranges`` (2, 4, 3), default the controller configuration's
    :meth:`~knee_fsm_ic.settings.ControllerConfig.initial_ranges`) until
    :func:`check_feasible` accepts one, walked on plant seed ``seed`` (the
    trial's, so that the check sees the same start-up as the trial), with the plant's
    ``person`` and ``reactive_gains``, and :func:`check_feasible`'s ``margin`` on the safety
    range (``inf``: feasible for walking, whatever the peak errors).

    Returns
    -------
    impedance : ndarray, shape (4, 3)
    checks : list of FeasibilityCheck
        Every candidate tried, the accepted one last.

    Raises
    ------
    NoFeasibleImpedanceError
        If no candidate is feasible in ``max_tries``, with the reasons (a RuntimeError).
    """
    if ranges is None:
        ranges = load_controller_config().initial_ranges()
    rng = np.random.default_rng([seed, 7])
    checks = []
    for _ in range(max_tries):
        candidate = rng.uniform(ranges[0], ranges[1])
        # The trial's own plant seed: the check walks exactly the trial's first strides.
        check = check_feasible(subject, task, candidate, seed=seed, detector=detector,
                               config=config, targets_path=targets_path, person=person,
                               reactive_gains=reactive_gains, margin=margin)
        checks.append(check)
        if check.accepted:
            return candidate, checks
    raise NoFeasibleImpedanceError(infeasible_message(checks, subject, task), checks)


def infeasible_message(checks: list[FeasibilityCheck], subject: str, task: str) -> str:
    """Why no candidate was feasible: the refusals by kind, and the closest candidate measured."""
    kinds: Counter[str] = Counter()
    for c in checks:
        reason = c.reason or ""
        if reason.startswith("peak error"):
            kinds[f"peak error in {PHASE_NAMES[int(np.nanargmax(np.abs(c.errors[:, 0])))]}"] += 1
        else:
            kinds["fall" if reason.startswith("fell") else "too few valid strides"] += 1
    measured = [c for c in checks if np.isfinite(c.errors[:, 0]).all()]
    name = load_subject(subject).name  # a subject given as a path is named by its name
    lines = [f"no feasible initial impedance for {name} on {task} in {len(checks)} tries: "
             + ", ".join(f"{k} {n}" for k, n in kinds.most_common())]
    if measured:
        best = min(measured, key=lambda c: np.abs(c.errors[:, 0]).max())
        errors = ", ".join(f"{PHASE_NAMES[p]} {e:+.1f}" for p, e in enumerate(best.errors[:, 0]))
        lines.append(f"closest candidate: peak errors [deg] {errors} ({best.reason})")
    lines.append(f"last: {checks[-1].reason}" if checks else "no candidate was tried")
    return "; ".join(lines)


def collect_samples(
    subject: str,
    task: str,
    n_samples: int,
    seed: int = 100,
    updates_per_trial: int = 30,
    max_trials: int = 20,
    detector: Detector = "reference",
    config: TunerConfig | None = None,
    targets_path: str | None = None,
) -> tuple[SampleSet, list[TrialResult]]:
    """Offline data: trials under varied random behaviour policies until every phase has ``n_samples``.

    Trial i uses plant seed, policy seed and initial-impedance seed ``seed + i``
    (a different random policy per trial, plus its exploration noise).
    """
    config = config or load_tuner_config()
    targets = load_targets(task, targets_path)
    data = SampleSet.empty()
    trials = []
    for i in range(max_trials):
        s = seed + i
        initial, _ = random_feasible_impedance(subject, task, s, detector=detector, config=config,
                                               targets_path=targets_path)
        trial = run_trial(subject, task, s, PolicyBank(config, seed=s), initial,
                          max_updates=updates_per_trial, detector=detector, config=config,
                          targets=targets)
        trials.append(trial)
        data = data.concatenate(trial.samples())
        if min(len(data.for_phase(p)) for p in range(N_PHASES)) >= n_samples:
            break
    meta = {"subject": subject, "task": task, "created_by": "kneesim.sim.tuning.collect_samples",
            "scaling": {"peak_error_deg": config.scaling.peak_error_deg,
                        "duration_error_fraction": config.scaling.duration_error_fraction}}
    return SampleSet(data.phase, data.x, data.u, data.g, data.x_next, meta=meta), trials


@dataclass(frozen=True)
class ComparisonRow:
    """One seed of the pre-trained vs random comparison (the seed's Table I)."""

    seed: int
    initial_impedance: np.ndarray
    pretrained: TrialResult
    random: TrialResult


def compare_initial_policies(
    subject: str,
    task: str,
    seeds: list[int],
    pretrained: PolicyBank,
    max_updates: int = 135,
    detector: Detector = "reference",
    config: TunerConfig | None = None,
    targets_path: str | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[ComparisonRow]:
    """Online PICE from a pre-trained and from a random initial policy, same start per seed.

    Per seed: one random feasible initial impedance, then two trials on the same
    plant seed: from a copy of ``pretrained`` (its H and data, exploration seeded
    by the trial seed) and from random policies seeded by the trial seed.
    """
    config = config or load_tuner_config()
    targets = load_targets(task, targets_path)
    rows = []
    H, data = pretrained.snapshot(), pretrained.training_data().filter_valid()[0]
    for seed in seeds:
        initial, _ = random_feasible_impedance(subject, task, seed, detector=detector,
                                               config=config, targets_path=targets_path)
        results = {}
        for name, bank in (("pretrained", PolicyBank(config, seed, initial=H, data=data)),
                           ("random", PolicyBank(config, seed))):
            results[name] = run_trial(subject, task, seed, bank, initial, max_updates=max_updates,
                                      detector=detector, config=config, targets=targets)
            if progress is not None:
                progress(f"seed {seed} {name}: {format_trial(results[name])}")
        rows.append(ComparisonRow(seed, initial, results["pretrained"], results["random"]))
    return rows


def format_trial(trial: TrialResult) -> str:
    """One-line summary: success, updates, phases updated online, resets, fall, wall time."""
    phases = ",".join(str(p + 1) for p in trial.updated_phases) or "-"
    fell = f", fell at {trial.fell_at:.0f} s" if trial.fell_at is not None else ""
    return (f"{'success' if trial.success else 'FAIL'} after {trial.n_updates} updates "
            f"(ended: {trial.end_reason}), policy updates in phases {phases}, {trial.resets} resets"
            f"{fell}, {trial.wall_time_s:.0f} s wall")


def comparison_table(rows: list[ComparisonRow]) -> str:
    """The seed's Table I: phases requiring policy updates and updates to success, per seed."""
    lines = [f"{'seed':>4} | {'phases updated':^23} | {'impedance updates':^21} | resets (pre/rnd)",
             f"{'':>4} | {'pre-trained':>11} {'random':>11} | {'pre-trained':>10} {'random':>10} |"]
    for r in rows:
        cells = []
        for t in (r.pretrained, r.random):
            cells.append(",".join(str(p + 1) for p in t.updated_phases) or "-")
        counts = [f"{t.n_updates}{'' if t.success else '*'}" for t in (r.pretrained, r.random)]
        lines.append(f"{r.seed:>4} | {cells[0]:>11} {cells[1]:>11} | {counts[0]:>10} {counts[1]:>10} | "
                     f"{r.pretrained.resets}/{r.random.resets}")
    lines.append("* = no trial success (cap, fall or guard)")
    return "\n".join(lines)
