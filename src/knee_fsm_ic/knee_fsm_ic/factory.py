"""The one way to build a knee controller: the FSM with a detector, or the ground-truth reference.

Every closed loop (``kneesim.closed_loop``, and through it walk, tune, the experiments and
the benchmarks) builds its controller here, and every controller steps with one signature,
``step(sample) -> torque [Nm]``, so no loop branches on the controller's type.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

from kneesim_core.sample import GroundTruth

from knee_fsm_ic.controller import FsmImpedanceController, ImpedanceControllerBase
from knee_fsm_ic.impedance import ImpedanceSet
from knee_fsm_ic.reference import GroundTruthPhaseController
from knee_fsm_ic.settings import ControllerConfig, load_controller_config

Controller = Literal["ds", "threshold", "reference"]
CONTROLLERS: tuple[Controller, ...] = ("ds", "threshold", "reference")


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
    elif kind in CONTROLLERS:
        controller = FsmImpedanceController(config.model_copy(update={"detector": kind}),
                                            body_weight_n=body_weight_n)
    else:
        raise ValueError(f"controller must be one of {', '.join(CONTROLLERS)}, got {kind!r}")
    if impedance is not None:
        accepted, reason = controller.set_impedance(impedance)
        if not accepted:
            raise ValueError(f"impedance refused: {reason}")
    return controller
