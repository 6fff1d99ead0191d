"""A per-subject starting impedance that does not depend on the targets (issue 23, item 2).

The seed's clinician starts each person from an impedance that is feasible for
that person, then tunes. The packaged starts (the FSM's ``controller.yaml``
impedance, ``knee_fsm_ic.factory.REFERENCE_IMPEDANCE`` for the reference) were found on
AB1, 75 kg. :func:`subject_start` gives every subject its own start with a short
procedure that looks at the person walking, never at the target features:

1. **Scale by body mass.** Knee moments in gait scale with body mass (moments
   are reported in Nm/kg), so the stiffness K and damping C of every phase are
   the packaged start's times M / 75 kg; the equilibrium angles theta_e (angles
   do not scale with mass) stay.
2. **Walk it** on the trial's controller and plant seed for 2 + ``strides``
   strides. It walks safely when the person does not fall, at most one judged
   stride is invalid (every phase present, in order, of a plausible duration:
   ``knee_fsm_ic.features``) and the FSM never enters safe mode.
3. **If not, stiffen or soften the stance**, in this fixed order, until one
   walks safely: stance K and C (STF, STE) x1.25, x1.5, x0.8. A heavier or
   weaker person needs more support in stance, a lighter one less.

When no candidate walks safely, :class:`NoSafeStartError` says so with each
candidate's measured reason. The random initial draws of a trial can then be
made around the subject's start (:func:`ranges_around`, ``kneesim tune
--initial subject-random``): the same relative spread as
the controller configuration's initial ranges
(:meth:`knee_fsm_ic.settings.ControllerConfig.initial_ranges`) around the FSM's default.

Whether a safe start can be *tuned* is a separate question that depends on the
targets: the update loop refuses a start whose peak errors leave the safety
range (``infeasible``), and :func:`kneesim.sim.tuning.random_feasible_impedance`
says how far the closest candidate was.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from gait_sim.subject import load_subject
from knee_fsm_ic.factory import REFERENCE_IMPEDANCE
from knee_fsm_ic.features import StrideFeatures
from knee_fsm_ic.impedance import ImpedanceBounds, ImpedanceSet, PhaseImpedance
from knee_fsm_ic.settings import load_controller_config

from kneesim.sim import closed_loop
from kneesim.sim.tuning import Detector

REFERENCE_MASS_KG = 75.0  # AB1, on whom the packaged starts were found
STANCE_LADDER = (1.0, 1.25, 1.5, 0.8)  # step 3: stance K and C multipliers, tried in order
STANCE = (0, 1)  # STF, STE


class NoSafeStartError(RuntimeError):
    """No candidate of the procedure walked safely; the message has every candidate's reason."""


@dataclass(frozen=True)
class StartCheck:
    """One candidate of the procedure: impedance (4, 3), stance multiplier, accepted, reason."""

    impedance: np.ndarray
    stance_scale: float
    accepted: bool
    reason: str | None


def packaged_start(detector: Detector) -> np.ndarray:
    """The packaged starting impedance of a controller (4, 3): K [Nm/deg], theta_e [deg], C [Nms/deg]."""
    if detector == "reference":
        return REFERENCE_IMPEDANCE.copy()
    return load_controller_config().impedance.to_set().as_array()


def walks_safely(subject: str, task: str, impedance: np.ndarray, seed: int = 0,
                 detector: Detector = "reference", strides: int = 15) -> str | None:
    """Walk ``impedance`` for 2 + ``strides`` strides; None if it walks safely, else why not.

    Target-free: no fall, at most one of the judged strides invalid (the first two,
    a start-up transient, are not judged), no safe-mode entry.
    """
    collected: list[StrideFeatures] = []

    def on_stride(stride: StrideFeatures) -> bool:
        collected.append(stride)
        return len(collected) >= strides + 2

    max_s = 3.0 * (strides + 2) + 5.0
    plant, controller = closed_loop.start(subject, task, seed=seed, controller=detector,
                                          impedance=ImpedanceSet.from_array(impedance))
    try:
        fell = closed_loop.run(plant, controller, max_s, on_stride=on_stride)
    finally:
        plant.close()
    if fell is not None:
        return f"fell at {fell:.2f} s"
    judged = collected[2:]
    if len(judged) < strides:
        return f"only {len(judged)} strides in {max_s:.0f} s"
    invalid = [s.reason for s in judged if not s.valid]
    if len(invalid) > 1:
        common = max(set(invalid), key=invalid.count)
        return f"{len(invalid)} of {len(judged)} strides invalid (most often: {common})"
    timeouts = getattr(controller, "timeouts", 0)
    if timeouts:
        return f"{timeouts} safe-mode entries"
    return None


def subject_start(subject: str, task: str, seed: int = 0, detector: Detector = "reference",
                  strides: int = 15, base: np.ndarray | None = None
                  ) -> tuple[np.ndarray, list[StartCheck]]:
    """The subject's starting impedance by the procedure of the module docstring.

    Parameters
    ----------
    subject, task : str
        Subject (shipped name or YAML path) and task.
    seed : int
        Plant seed of the walks (the trial's, so that they see the trial's start-up).
    detector : {"reference", "ds", "threshold"}
        The trial's controller.
    strides : int
        Strides judged per candidate (after 2 of start-up).
    base : ndarray (4, 3), optional
        The 75 kg start that is scaled (default: the controller's packaged start).

    Returns
    -------
    impedance : ndarray, shape (4, 3)
    checks : list of StartCheck
        Every candidate walked, the accepted one last.

    Raises
    ------
    NoSafeStartError
        If no candidate walks safely, with each candidate's measured reason.
    """
    bounds = load_controller_config().impedance_bounds.to_bounds()
    mass = load_subject(subject).body.mass_kg
    base = (packaged_start(detector) if base is None else np.array(base, dtype=float))
    base[:, [0, 2]] *= mass / REFERENCE_MASS_KG
    checks = []
    for scale in STANCE_LADDER:
        candidate = base.copy()
        candidate[np.ix_(STANCE, (0, 2))] *= scale  # K and C of STF and STE
        candidate = _clip(candidate, bounds)
        reason = walks_safely(subject, task, candidate, seed, detector, strides)
        checks.append(StartCheck(candidate, scale, reason is None, reason))
        if reason is None:
            return candidate, checks
    tried = "; ".join(f"stance x{c.stance_scale:g}: {c.reason}" for c in checks)
    raise NoSafeStartError(f"no safe starting impedance for {subject} on {task} ({detector}): body mass "
                      f"{mass:g} kg, K and C scaled by {mass / REFERENCE_MASS_KG:.2f}; {tried}")


def _clip(impedance: np.ndarray, bounds: ImpedanceBounds) -> np.ndarray:
    return np.array([bounds.clip(PhaseImpedance(*map(float, row))).as_array() for row in impedance])


def ranges_around(start: np.ndarray) -> np.ndarray:
    """Random-draw ranges (2, 4, 3) around ``start`` with the spread of the default's.

    :meth:`~knee_fsm_ic.settings.ControllerConfig.initial_ranges` spreads K and C by a factor (0.6 to 1.4)
    and theta_e by an offset around the FSM's default; the same factors and offsets
    are applied to ``start``. A parameter that is 0 in the default (STE's damping)
    keeps its absolute range. Both ends are clipped to the controller's bounds.
    """
    config = load_controller_config()
    default = config.impedance.to_set().as_array()
    bounds = config.impedance_bounds.to_bounds()
    around_default = config.initial_ranges()
    ranges = np.empty_like(around_default)
    for side in range(2):
        relative = np.divide(around_default[side], default, out=np.ones_like(default), where=default != 0)
        ranges[side] = np.where(default != 0, start * relative, around_default[side])
        ranges[side][:, 1] = start[:, 1] + around_default[side][:, 1] - default[:, 1]
        ranges[side] = _clip(ranges[side], bounds)
    return ranges
