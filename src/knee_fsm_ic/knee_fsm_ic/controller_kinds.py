"""The names of the controllers :func:`knee_fsm_ic.factory.make_controller` builds.

A module of its own, importing nothing but :mod:`typing`, so that the command line can offer
the names as choices without importing the factory (which loads the controller, the detectors
and pydantic: about 1.4 s on ``kneesim --help``). The factory, the detectors' registry
(:data:`knee_fsm_ic.detectors.DETECTOR_BUILDERS`), the controller configuration's ``detector``
field and the command line all take the names from here; a test checks that the registry
builds exactly :data:`DETECTORS`.
"""

from __future__ import annotations

from typing import Literal, get_args

Detector = Literal["ds", "threshold"]
"""An FSM gait-event detector: Dempster-Shafer evidence (the default) or the lab's thresholds."""
Controller = Literal[Detector, "reference"]
"""A controller: the FSM with one of the :data:`Detector` s, or the ground-truth-phase reference."""

DETECTORS: tuple[Detector, ...] = get_args(Detector)
CONTROLLERS: tuple[Controller, ...] = get_args(Controller)
