"""Real-time factor of the plant at 1 kHz, closed with the ground-truth-phase controller.

Prints simulated seconds per wall second for the bare plant (zero torque) and
for the closed loop, and their ratio, on one core; and, for the closed loop,
how a step's time splits between Bullet's physics step, pybullet's other calls
(joint torques, joint states, contact points), the plant's own Python and the
controller. The pybullet calls alone bound the real-time factor of any plant
that drives pybullet from Python: the "ceiling" line.

With ``--person reactive`` the plant's person is gait_sim.person's, with ``--person reflex``
gait_sim.reflex's (both at knee_fsm_ic.factory.PUBLISHED_IMPEDANCE). With this controller they
fall after a few seconds (issue 19), so time them over what they walk: ``--person reactive --seconds 3.5``.

``--reflex-gains searched``: the reflex person with gait_sim.reflex.SEARCHED_GAINS, which walk;
``--reactive-gains both_tasks`` (any of benchmarks/plant_physiology.py's names): the reactive
person with those gains (with this controller it falls at 8.4 s: ``--seconds 8``). A run in
which the person falls says when. The last line is the closed loop's real-time factor over the ceiling
of the same run (issue 19's goal: >= 0.5).

Run: .venv/bin/python benchmarks/plant_rtf.py [--solver-iterations N] [--person reactive|reflex] [--seconds S]
     [--reflex-gains default|searched] [--reactive-gains default|both_tasks|...]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

from gait_sim.person import ReactiveGains
from gait_sim.plant import PERSONS, SOLVER_ITERATIONS, Plant
from gait_sim.reflex import SEARCHED_GAINS, ReflexGains
from gait_sim.subject import load_subject, load_task
from knee_fsm_ic.factory import PUBLISHED_IMPEDANCE, REFERENCE_IMPEDANCE
from knee_fsm_ic.impedance import ImpedanceSet
from knee_fsm_ic.reference import GroundTruthPhaseController
from knee_fsm_ic.settings import load_controller_config
from plant_physiology import REACTIVE_GAINS

SECONDS = 20.0
# The plant's bound pybullet calls (gait_sim.plant.Plant.__init__), timed in the split run.
PYBULLET_CALLS = ("_step_simulation", "_set_motors", "_get_joint_states", "_get_contact_points")


def _timed(call: Callable, totals: dict[str, float], name: str) -> Callable:
    def timed_call(*args, **kwargs):
        start = time.perf_counter()
        result = call(*args, **kwargs)
        totals[name] += time.perf_counter() - start
        return result
    return timed_call


def run(closed_loop: bool, solver_iterations: int, split: bool = False,
        person: str = "scripted", seconds: float = SECONDS,
        reflex_gains: ReflexGains | None = None,
        reactive_gains: ReactiveGains | None = None) -> tuple[float, dict[str, float]]:
    """Real-time factor, and (if ``split``) the seconds per step in each pybullet call and the controller."""
    plant = Plant(load_subject("AB1"), load_task("treadmill"), seed=0, solver_iterations=solver_iterations,
                  person=person, reflex_gains=reflex_gains, reactive_gains=reactive_gains)
    impedance = PUBLISHED_IMPEDANCE if plant.reactive else REFERENCE_IMPEDANCE
    controller = GroundTruthPhaseController(ImpedanceSet.from_array(impedance),
                                            load_controller_config().impedance_bounds.to_bounds(),
                                            truth=lambda: plant.truth)
    totals = dict.fromkeys((*PYBULLET_CALLS, "controller"), 0.0)
    control = controller.step
    if split:
        for name in PYBULLET_CALLS:
            setattr(plant, name, _timed(getattr(plant, name), totals, name))
        control = _timed(control, totals, "controller")
    steps = int(seconds / plant.dt)
    torque = 0.0
    start = time.perf_counter()
    fell_at = None
    for _ in range(steps):
        sample = plant.step(torque)
        if closed_loop:
            torque = control(sample)
            if fell_at is None and plant.truth.fallen:
                fell_at = plant.t
    elapsed = time.perf_counter() - start
    plant.close()
    if fell_at is not None and not split:  # the rest of the run timed a body on the floor
        print(f"  (the person fell at {fell_at:.2f} s of {seconds:g}: {plant.fall_reason})")
    return seconds / elapsed, {name: total / steps for name, total in totals.items()}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--solver-iterations", type=int, default=SOLVER_ITERATIONS,
                        help=f"of Bullet's contact solver per step (the plant's default: {SOLVER_ITERATIONS})")
    parser.add_argument("--person", choices=PERSONS, default="scripted")
    parser.add_argument("--seconds", type=float, default=SECONDS, help="simulated per run [s]")
    parser.add_argument("--reflex-gains", choices=("default", "searched"), default="default")
    parser.add_argument("--reactive-gains", choices=REACTIVE_GAINS, default="default")
    args = parser.parse_args()
    iterations = args.solver_iterations
    kwargs = {"person": args.person, "seconds": args.seconds,
              "reflex_gains": SEARCHED_GAINS if args.reflex_gains == "searched" else None,
              "reactive_gains": REACTIVE_GAINS[args.reactive_gains]}
    (bare, _), (closed, _) = run(False, iterations, **kwargs), run(True, iterations, **kwargs)
    print(f"plant alone (zero torque): {bare:6.1f} x real time at 1 kHz")
    print(f"closed loop (reference controller): {closed:6.1f} x real time at 1 kHz")
    print(f"controller cost: closed / bare = {closed / bare:.2f}; goal >= 20 x real time")

    # The split comes from a second run with each call timed; the plant's own Python is what
    # is left of the untimed run's step, so that it does not include the timers' cost.
    _, per_step = run(True, iterations, split=True, **kwargs)
    us = {name: 1e6 * seconds for name, seconds in per_step.items()}
    step_us = 1e3 / closed
    bullet, controller = us["_step_simulation"], us["controller"]
    other_calls = sum(us[name] for name in PYBULLET_CALLS[1:])
    plant_python = step_us - bullet - other_calls - controller
    print(f"closed loop, one step: {step_us:.1f} us, of which (from a second, timed run)")
    print(f"  Bullet's step {bullet:5.1f} us, pybullet's other calls {other_calls:4.1f} us "
          f"(torques {us['_set_motors']:.1f}, joint states {us['_get_joint_states']:.1f}, "
          f"contacts {us['_get_contact_points']:.1f})")
    print(f"  the plant's Python {plant_python:5.1f} us, the controller {controller:4.1f} us")
    ceiling = 1e3 / (bullet + other_calls)
    print(f"ceiling: the pybullet calls alone allow {ceiling:.1f} x real time")
    print(f"closed loop / ceiling = {closed / ceiling:.2f} (goal >= 0.5)")
