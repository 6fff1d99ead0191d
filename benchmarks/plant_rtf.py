"""Real-time factor of the plant at 1 kHz, closed with the ground-truth-phase controller.

Prints simulated seconds per wall second for the bare plant (zero torque) and
for the closed loop, and their ratio, on one core; and, for the closed loop,
how a step's time splits between Bullet's physics step and the Python around
it (the person, sensors, contact forces, pybullet calls, the controller).

Run: .venv/bin/python benchmarks/plant_rtf.py [--solver-iterations N]
"""

from __future__ import annotations

import argparse
import time

from gait_sim.plant import SOLVER_ITERATIONS, Plant
from gait_sim.subject import load_subject, load_task
from knee_fsm_ic.impedance import ImpedanceBounds, ImpedanceSet
from knee_fsm_ic.reference import GroundTruthPhaseController
from kneesim.walk import DEFAULT_IMPEDANCE

SECONDS = 20.0


def run(closed_loop: bool, solver_iterations: int, time_physics: bool = False) -> tuple[float, float]:
    """Real-time factor, and the share of the wall time spent in Bullet's step (0 unless timed)."""
    plant = Plant(load_subject("AB1"), load_task("treadmill"), seed=0, solver_iterations=solver_iterations)
    controller = GroundTruthPhaseController(
        ImpedanceSet.from_array(DEFAULT_IMPEDANCE), ImpedanceBounds()
    )
    physics, physics_s = plant._step_simulation, 0.0

    def timed_physics() -> None:
        nonlocal physics_s
        start = time.perf_counter()
        physics()
        physics_s += time.perf_counter() - start

    if time_physics:
        plant._step_simulation = timed_physics
    torque = 0.0
    start = time.perf_counter()
    for _ in range(int(SECONDS / plant.dt)):
        sample = plant.step(torque)
        if closed_loop:
            torque = controller.step(sample, plant.truth)
    elapsed = time.perf_counter() - start
    plant.close()
    return SECONDS / elapsed, physics_s / elapsed


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--solver-iterations", type=int, default=SOLVER_ITERATIONS,
                        help=f"of Bullet's contact solver per step (the plant's default: {SOLVER_ITERATIONS})")
    iterations = parser.parse_args().solver_iterations
    (bare, _), (closed, _) = run(False, iterations), run(True, iterations)
    print(f"plant alone (zero torque): {bare:6.1f} x real time at 1 kHz")
    print(f"closed loop (reference controller): {closed:6.1f} x real time at 1 kHz")
    print(f"controller cost: closed / bare = {closed / bare:.2f}; goal >= 20 x real time")
    timed, share = run(True, iterations, time_physics=True)
    step_us = 1e3 / timed
    print(f"closed loop, one step: {step_us:.1f} us, of which Bullet's step {share * step_us:.1f} us "
          f"({share:.0%}); the rest is Python (timed run: {timed:.1f} x real time)")
