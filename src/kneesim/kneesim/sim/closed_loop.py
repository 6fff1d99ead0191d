"""The closed loop: the plant stepped with a knee controller, one sample at a time, at full speed.

The in-process fast path that ``kneesim walk``, ``kneesim tune`` (:mod:`kneesim.sim.tuning`), the
experiments and the benchmarks share: the same plant and controller objects the ROS nodes wrap.
Per 1 ms sample::

    sample = plant.step(torque)
    torque = controller.step(sample)              # FSM, or ground-truth phases
    on_sample(sample, plant.truth, torque)        # the caller's record
    stride = tracker.update(t, angle_deg, controller.phase)
    stop = on_stride(stride)                      # per completed stride

:func:`start` builds the pair (the plant with its person and the person's gains, the controller
from :func:`knee_fsm_ic.factory.make_controller`); :func:`run` steps it until a callback stops
it, the person falls, or the time is up.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from gait_sim.person import ReactiveGains
from gait_sim.plant import SOLVER_ITERATIONS, Plant
from gait_sim.reflex import ReflexGains
from gait_sim.subject import load_subject, load_task
from knee_fsm_ic.controller import ImpedanceControllerBase
from knee_fsm_ic.factory import make_controller
from knee_fsm_ic.features import StrideFeatures, StrideFeatureTracker
from knee_fsm_ic.impedance import ImpedanceSet
from kneesim_core.sample import GroundTruth, SensorSample


def start(
    subject: str,
    task: str,
    *,
    seed: int = 0,
    controller: str = "ds",
    impedance: ImpedanceSet | None = None,
    person: str = "scripted",
    reactive_gains: ReactiveGains | None = None,
    reflex_gains: ReflexGains | None = None,
    solver_iterations: int = SOLVER_ITERATIONS,
) -> tuple[Plant, ImpedanceControllerBase]:
    """The plant of ``subject`` on ``task`` and the controller that closes it (both open).

    Parameters
    ----------
    subject, task : str
        Shipped subject (or subject YAML) and task names.
    seed : int
        Seed of the plant's variability and noise.
    controller : {"ds", "threshold", "reference"}
        See :func:`knee_fsm_ic.factory.make_controller`.
    impedance : ImpedanceSet, optional
        In force from the first sample; default: the controller configuration's.
    person : {"scripted", "reactive", "reflex"}
        The plant's person (:class:`~gait_sim.plant.Plant`).
    reactive_gains : ReactiveGains, optional
        The reactive person's gains (default: the plant's; the other persons ignore them).
    reflex_gains : ReflexGains, optional
        The reflex person's gains (default: the plant's; the other persons ignore them).
    solver_iterations : int
        Iterations of Bullet's contact solver per step.

    Raises
    ------
    ValueError
        If the controller is unknown or ``impedance`` is refused; the plant is closed then.
    """
    plant = Plant(load_subject(subject), load_task(task), seed=seed, solver_iterations=solver_iterations,
                  person=person, reactive_gains=reactive_gains, reflex_gains=reflex_gains)
    try:
        return plant, make_controller(controller, body_weight_n=plant.body_weight, truth=lambda: plant.truth,
                                      impedance=impedance)
    except ValueError:
        plant.close()
        raise


def run(
    plant: Plant,
    controller: ImpedanceControllerBase,
    seconds: float,
    on_sample: Callable[[SensorSample, GroundTruth, float], None] | None = None,
    on_stride: Callable[[StrideFeatures], bool] | None = None,
) -> float | None:
    """Step ``plant`` and ``controller`` for ``seconds`` of simulated time.

    Parameters
    ----------
    on_sample : callable, optional
        Called after every step with the sample, the plant's truth and the torque [Nm]
        the controller answered.
    on_stride : callable, optional
        Called with each completed stride's features (cut at the controller's heel
        strikes); returning True stops the loop.

    Returns
    -------
    float or None
        The time [s] the person fell (the loop stops there), or None.
    """
    tracker = StrideFeatureTracker()
    torque = 0.0
    for _ in range(int(round(seconds / plant.dt))):
        sample = plant.step(torque)
        truth = plant.truth
        torque = controller.step(sample)
        if on_sample is not None:
            on_sample(sample, truth, torque)
        stride = tracker.update(sample.t, math.degrees(sample.knee_angle), controller.phase)
        if stride is not None and on_stride is not None and on_stride(stride):
            return None
        if truth.fallen:
            return truth.t
    return None
