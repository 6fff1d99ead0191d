"""Real-time factor of the plant at 1 kHz, closed with the ground-truth-phase controller.

Prints simulated seconds per wall second for the bare plant (zero torque) and
for the closed loop, and their ratio, on one core.
"""

from __future__ import annotations

import time

from gait_sim.plant import Plant
from gait_sim.subject import load_subject, load_task
from knee_fsm_ic.impedance import ImpedanceBounds, ImpedanceSet
from knee_fsm_ic.reference import GroundTruthPhaseController
from kneesim.walk import DEFAULT_IMPEDANCE

SECONDS = 20.0


def run(closed_loop: bool) -> float:
    plant = Plant(load_subject("AB1"), load_task("treadmill"), seed=0)
    controller = GroundTruthPhaseController(
        ImpedanceSet.from_array(DEFAULT_IMPEDANCE), ImpedanceBounds()
    )
    torque = 0.0
    start = time.perf_counter()
    for _ in range(int(SECONDS / plant.dt)):
        sample = plant.step(torque)
        if closed_loop:
            torque = controller.step(sample, plant.truth)
    elapsed = time.perf_counter() - start
    plant.close()
    return SECONDS / elapsed


if __name__ == "__main__":
    bare, closed = run(False), run(True)
    print(f"plant alone (zero torque): {bare:6.1f} x real time at 1 kHz")
    print(f"closed loop (reference controller): {closed:6.1f} x real time at 1 kHz")
    print(f"controller cost: closed / bare = {closed / bare:.2f}; goal >= 20 x real time")
