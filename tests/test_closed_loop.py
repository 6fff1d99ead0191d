"""Issue 21, point 4: one closed loop (kneesim.sim.closed_loop) under walk, tune, subject starts and benchmarks.

The runner stops where its callbacks say and at a fall, and records what the controller answered;
no other module of kneesim steps the plant itself.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
from gait_sim.person import ReactiveGains
from knee_fsm_ic.factory import REFERENCE_IMPEDANCE
from knee_fsm_ic.impedance import ImpedanceSet
from kneesim.sim import closed_loop

ROOT = Path(__file__).resolve().parents[1]
# Loops of their own, for what they time or search: the split of the plant's and the controller's
# wall time (controller_cost, plant_rtf) and the reflex person's gain search (the reactive
# person's walks through kneesim.sim.walk.walk, and so the one loop).
OWN_LOOPS = {"benchmarks/controller_cost.py", "benchmarks/plant_rtf.py", "benchmarks/fit_reflex_person.py"}


def test_the_runner_stops_at_the_stride_its_callback_asks_and_records_every_sample() -> None:
    plant, controller = closed_loop.start("AB1", "treadmill", seed=0, controller="reference",
                                          impedance=ImpedanceSet.from_array(REFERENCE_IMPEDANCE))
    samples, strides = [], []
    try:
        fell = closed_loop.run(plant, controller, 10.0, lambda s, truth, torque: samples.append((s.t, torque)),
                               lambda stride: strides.append(stride) or len(strides) == 2)
    finally:
        plant.close()
    assert fell is None and len(strides) == 2
    assert 1.5 < samples[-1][0] < 4.0  # two strides of about 1.3 s after the first heel strike
    assert len(samples) == round(samples[-1][0] / plant.dt)  # one record per step, none skipped
    assert samples[-1][1] == controller.torque


def test_the_runner_takes_the_person_and_its_gains_and_returns_the_fall() -> None:
    gains = ReactiveGains()
    plant, controller = closed_loop.start("AB1", "treadmill", person="reactive", reactive_gains=gains)
    try:
        fell = closed_loop.run(plant, controller, 20.0)
    finally:
        plant.close()
    assert plant.reactive and plant.reactive_gains is gains
    assert fell is not None and fell == pytest.approx(plant.t)  # with its default gains it falls (README)


def test_an_impedance_out_of_bounds_is_refused_and_the_plant_closed() -> None:
    stiff = REFERENCE_IMPEDANCE.copy()
    stiff[0, 0] = 1e3
    with pytest.raises(ValueError, match="impedance refused: STF"):
        closed_loop.start("AB1", "treadmill", controller="ds", impedance=ImpedanceSet.from_array(stiff))


def _steps_a_plant(path: Path) -> bool:
    """Whether the module calls ``plant.step(...)`` (code, not docstrings)."""
    return any(isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "step"
               and isinstance(node.func.value, ast.Name) and node.func.value.id == "plant"
               for node in ast.walk(ast.parse(path.read_text())))


def test_no_other_module_steps_the_plant_itself() -> None:
    steppers = {str(path.relative_to(ROOT)) for folder in ("src/kneesim", "benchmarks")
                for path in (ROOT / folder).rglob("*.py") if _steps_a_plant(path)}
    assert steppers - OWN_LOOPS == {"src/kneesim/kneesim/sim/closed_loop.py"}
    assert steppers >= OWN_LOOPS  # the exceptions are real loops
