"""The one way to build a knee controller: the FSM with a detector, or the ground-truth reference.

Every closed loop (``kneesim.sim.closed_loop``, and through it walk, tune, the experiments and
the benchmarks) builds its controller here, and every controller steps with one signature,
``step(sample) -> torque [Nm]``, so no loop branches on the controller's type.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from kneesim_core.sample import GroundTruth

from knee_fsm_ic.controller import FsmImpedanceController, ImpedanceControllerBase
from knee_fsm_ic.controller_kinds import CONTROLLERS, DETECTORS  # CONTROLLERS: also for the factory's users
from knee_fsm_ic.impedance import ImpedanceSet
from knee_fsm_ic.reference import GroundTruthPhaseController
from knee_fsm_ic.settings import ControllerConfig, load_controller_config

# The impedance sets a closed loop starts from when it is given none, besides the FSM's own (the
# `impedance` block of config/controller.yaml), shape (N_PHASES, N_PARAMS).
#
# The reference controller's (ground-truth phases; kneesim walk --detector reference), found by
# hand against the plant (issue 2): K [Nm/deg], theta_e [deg], C [Nms/deg] for STF, STE, SWF, SWE. On AB1's
# treadmill walk it puts all four peak features within 1.5 deg of the treadmill targets
# (config/targets.yaml of knee_fsm_ic; tests/test_plant.py measures it). The FSM's default, the
# `impedance` block of knee_fsm_ic's config/controller.yaml, is a different set: found by
# search, it puts the durations in the target set too (the comments there say how and why).
# STE keeps STF's stiffness, and its equilibrium near STF's, so that the knee torque does not
# drop at the stance-flexion peak: an STE of 1 Nm/deg towards 10 deg let a knee held at -50 Nm
# go at once, the knee yielded, and the body it dropped loaded TF2's prosthesis with 1.3-1.4 BW
# in mid-stance on level ground (benchmarks/load_peak.py --detector reference).
REFERENCE_IMPEDANCE = np.array(
    [[3.6, 0.0, 0.05], [3.6, 4.0, 0.05], [0.6, 41.0, 0.02], [2.0, 8.0, 0.08]]
)
# Default impedance for the reactive person (gait_sim.person), chosen inside the published
# powered-knee ranges (shared/reference/pice-parameters.md, "Typical knee impedance": Sup et al.
# 2009 and the plausible ranges), not searched: K [Nm/deg], theta_e [deg], C [Nms/deg] for
# STF, STE, SWF, SWE. Stance phases near the middle of K 2.5-5, theta_e 6-14, C 0.02-0.06; SWF
# Sup's 0.10-0.15 / 65 / 0.01-0.02; SWE K 0.10-0.25, theta_e 0-5, C 0.03.
PUBLISHED_IMPEDANCE = np.array(
    [[3.5, 8.0, 0.04], [2.5, 10.0, 0.03], [0.12, 65.0, 0.015], [0.2, 3.0, 0.03]]
)


def make_controller(
    kind: str,
    *,
    body_weight_n: float,
    truth: Callable[[], GroundTruth] | None = None,
    impedance: ImpedanceSet | None = None,
    config: ControllerConfig | None = None,
) -> ImpedanceControllerBase:
    """The controller ``kind`` names, with ``impedance`` in force.

    Parameters
    ----------
    kind : {"ds", "threshold", "reference"}
        The FSM controller with the Dempster-Shafer or the threshold detector, or
        :class:`~knee_fsm_ic.reference.GroundTruthPhaseController`.
    body_weight_n : float
        The subject's body weight [N] (the FSM's detector scales loads by it).
    truth : callable, optional
        The simulator's ground truth per sample; required by ``"reference"``.
    impedance : ImpedanceSet, optional
        Put in force before the first sample; default: the configuration's ``impedance``.
    config : ControllerConfig, optional
        Default: the packaged ``config/controller.yaml``.

    Raises
    ------
    ValueError
        If ``kind`` is unknown, ``"reference"`` has no ``truth``, or ``impedance`` is refused
        (outside the bounds; the message says which phase and parameter).
    """
    config = load_controller_config() if config is None else config
    if kind == "reference":
        if truth is None:
            raise ValueError("the reference controller needs the ground truth (truth=...)")
        controller: ImpedanceControllerBase = GroundTruthPhaseController.from_config(config, truth)
    elif kind in DETECTORS:
        controller = FsmImpedanceController(config.model_copy(update={"detector": kind}),
                                            body_weight_n=body_weight_n)
    else:
        raise ValueError(f"controller must be one of {', '.join(CONTROLLERS)}, got {kind!r}")
    if impedance is not None:
        accepted, reason = controller.set_impedance(impedance)
        if not accepted:
            raise ValueError(f"impedance refused: {reason}")
    return controller
