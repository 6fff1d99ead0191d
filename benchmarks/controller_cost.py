"""Cost of the FSM impedance controller: per sample, and in closed loop with the plant.

1. Per-sample cost [us] of the controllers alone, stepping samples recorded from a
   walk of the plant (so the detectors see real gait, transitions included): the FSM
   with the Dempster-Shafer and with the threshold detector, and the ground-truth
   reference for comparison. Best of several passes, each with a fresh controller.
2. Closed-loop real-time factor (simulated seconds per wall second at 1 kHz) of the plant
   with each controller, in the same run, with the share of wall time spent in the plant
   (``plant.step``) and in the controller. The requirement of issue 3: the controller must
   not cut the plant's speed by more than half, i.e. plant + FSM >= 0.5 x plant alone,
   where "plant alone" is the plant's own stepping time in the same loop.

Run: ``python benchmarks/controller_cost.py [--subject AB1 --task treadmill --seconds 20]``.
"""

from __future__ import annotations

import argparse
import time

from gait_sim.plant import Plant
from gait_sim.subject import load_subject, load_task
from knee_fsm_ic.factory import CONTROLLERS, make_controller
from kneesim_core.sample import GroundTruth, SensorSample


def closed_loop(subject: str, task: str, seconds: float, name: str,
                record: bool = False) -> tuple[dict[str, float], list[tuple[SensorSample, GroundTruth]]]:
    """Walk with controller ``name``; wall times of the whole loop, the plant and the controller."""
    plant = Plant(load_subject(subject), load_task(task), seed=0)
    controller = make_controller(name, body_weight_n=plant.body_weight, truth=lambda: plant.truth)
    recorded = []
    clock = time.perf_counter
    torque, plant_s, controller_s = 0.0, 0.0, 0.0
    start = clock()
    for _ in range(int(round(seconds / plant.dt))):
        t0 = clock()
        sample = plant.step(torque)
        truth = plant.truth
        t1 = clock()
        torque = controller.step(sample)
        t2 = clock()
        plant_s += t1 - t0
        controller_s += t2 - t1
        if record:
            recorded.append((sample, truth))
        if truth.fallen:
            break
    total_s = clock() - start
    simulated = plant.t
    plant.close()
    return {"simulated_s": simulated, "total_s": total_s, "plant_s": plant_s,
            "controller_s": controller_s}, recorded


def replay_cost_us(name: str, recorded: list[tuple[SensorSample, GroundTruth]], body_weight_n: float,
                   repeats: int = 5) -> float:
    """Best-of-``repeats`` cost per sample [us] of a fresh controller over the recorded samples."""
    best = float("inf")
    for _ in range(repeats):
        stepped = [None]  # the recorded truth of the sample being stepped (the reference's phase source)
        controller = make_controller(name, body_weight_n=body_weight_n, truth=lambda s=stepped: s[0])
        step = controller.step
        start = time.perf_counter()
        for sample, stepped[0] in recorded:
            step(sample)
        best = min(best, time.perf_counter() - start)
    return 1e6 * best / len(recorded)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--subject", default="AB1")
    parser.add_argument("--task", default="treadmill")
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated time per walk [s]")
    args = parser.parse_args()
    body_weight = load_subject(args.subject).body.mass_kg * 9.81

    print(f"{args.subject}, {args.task}, {args.seconds:g} s per walk, one core")
    loops, recorded = {}, None
    for name in CONTROLLERS:
        loops[name], samples = closed_loop(args.subject, args.task, args.seconds, name,
                                           record=name == "ds")
        recorded = samples or recorded

    print(f"\n1. controller alone, {len(recorded)} recorded samples (DS walk), best of 5 passes:")
    cost = {name: replay_cost_us(name, recorded, body_weight) for name in CONTROLLERS}
    for name in CONTROLLERS:
        print(f"   {name:9s} {cost[name]:6.2f} us per sample")
    print(f"   ratios: ds / threshold {cost['ds'] / cost['threshold']:.2f}, "
          f"ds / reference {cost['ds'] / cost['reference']:.2f}")

    print("\n2. closed loop at 1 kHz (real-time factor = simulated s / wall s):")
    rtf = {}
    for name in CONTROLLERS:
        loop = loops[name]
        rtf[name] = loop["simulated_s"] / loop["total_s"]
        plant_only = loop["simulated_s"] / loop["plant_s"]
        print(f"   plant + {name:9s} {rtf[name]:6.1f} x real time over {loop['simulated_s']:5.1f} s "
              f"(plant alone in this loop {plant_only:6.1f} x; controller "
              f"{1e6 * loop['controller_s'] / (loop['simulated_s'] * 1000):5.2f} us per sample, "
              f"{100 * loop['controller_s'] / loop['total_s']:4.1f} % of wall time)")
    ds = loops["ds"]
    kept = (ds["simulated_s"] / ds["total_s"]) / (ds["simulated_s"] / ds["plant_s"])
    print(f"   ratios: plant+ds / plant+reference {rtf['ds'] / rtf['reference']:.2f}; "
          f"plant+ds / plant alone {kept:.2f} (requirement >= 0.5: {'met' if kept >= 0.5 else 'NOT met'})")


if __name__ == "__main__":
    main()
