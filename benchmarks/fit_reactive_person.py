"""CMA-ES over the reactive person's gains, scored on physiology and survival only (issue 19).

Each candidate :class:`gait_sim.person.ReactiveGains` walks the FSM controller (DS detector)
at kneesim.walk.PUBLISHED_IMPEDANCE in each case of ``--cases`` (subject, task, noise seed)
for up to ``--seconds``. Its cost (lower is better) is

    (1 - mean fraction of the walk survived)
    + 0.25 * mean over cases of min(1, |stride - 1.35 s| / 1.35 s)
    + 0.25 * mean over cases of min(1, distance of the stance fraction from 0.58-0.70 / 0.1)

where stride and stance fraction are the prosthetic leg's, from the person's own contact
events (normative-gait.md: at 0.6 m/s a stride of 1.3-1.4 s; issue 19: stance 0.58-0.70). A
case with fewer than two strides scores 1 on both. Nothing about the knee controller's
features or PICE outcomes enters the cost.

The search runs in one process (the machine is shared) and checkpoints after every
generation: ``--out`` (JSON: the best gains, their cost and per-case walks) and
``--out``.pkl (CMA-ES's state). Run it again with the same ``--out`` to resume;
``--start`` another checkpoint's JSON to search around its best gains. The cost has no
gradient below a stance fraction of 0.48 (the cap of its stance term): a search that starts
there (gait_sim.person.AB1_TREADMILL_GAINS, 0.315) is not pulled towards longer stances.

Run: timeout 900 .venv/bin/python benchmarks/fit_reactive_person.py --out /tmp/fit.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import pickle
import time
from pathlib import Path

import cma
import numpy as np
from gait_sim.person import LegState, ReactiveGains
from gait_sim.plant import Plant
from gait_sim.subject import load_subject, load_task
from knee_fsm_ic.controller import FsmImpedanceController
from knee_fsm_ic.factory import PUBLISHED_IMPEDANCE
from knee_fsm_ic.impedance import ImpedanceSet
from knee_fsm_ic.settings import load_controller_config

STRIDE_TARGET_S = 1.35  # normative-gait.md, 0.6 m/s treadmill
STANCE_RANGE = (0.58, 0.70)  # issue 19's acceptance
# Searched gains and the scale of one unit of CMA-ES's coordinate (it starts at the
# defaults with sigma 1); values are clipped to [lo, hi].
SEARCH = (
    ("lean_target", 0.05, -0.1, 0.3),
    ("trunk_stiffness", 2.0, 1.0, 20.0),
    ("trunk_damping_time", 0.08, 0.05, 0.6),
    ("swing_hip", 0.08, 0.0, 0.6),
    ("c_d", 0.3, 0.0, 2.5),
    ("c_v", 0.15, 0.0, 1.5),
    ("hip_stiffness", 2.0, 2.0, 25.0),
    ("hip_damping_time", 0.03, 0.02, 0.3),
    ("pre_swing_hip_gain", 0.15, 0.0, 1.0),
    ("min_swing_s", 0.05, 0.15, 0.6),
    ("early_swing_s", 0.05, 0.1, 0.5),
    ("stance_knee", 0.05, 0.0, 0.4),
    ("swing_knee_early", 0.15, 0.4, 1.5),
    ("knee_stiffness", 1.5, 1.0, 15.0),
    ("push_off_ankle", 0.08, -0.5, 0.1),
    ("vault_ankle", 0.08, -0.6, 0.0),
    ("vault_s", 0.05, 0.05, 0.5),
    ("swing_ankle", 0.08, 0.0, 0.6),
    ("ankle_stiffness", 2.0, 2.0, 25.0),
    ("knee_guard", 2.0, 0.0, 20.0),
    ("weight_shift_s", 0.03, 0.0, 0.2),
)
DEFAULT_CASES = ("AB1:treadmill:0", "AB1:treadmill:1", "AB1:treadmill:2", "TF1:treadmill:0")


def gains_from(x: np.ndarray, base: ReactiveGains) -> ReactiveGains:
    """The gains at CMA-ES coordinate ``x`` (shape (len(SEARCH),)) around ``base``."""
    values = {}
    for xi, (name, scale, lo, hi) in zip(x, SEARCH, strict=True):
        values[name] = float(min(max(getattr(base, name) + scale * xi, lo), hi))
    return dataclasses.replace(base, **values)


def walk_case(subject: str, task: str, seed: int, seconds: float, gains: ReactiveGains) -> dict[str, float]:
    """Walk one case; seconds survived and the prosthetic leg's mean stride [s] and stance fraction."""
    plant = Plant(load_subject(subject), load_task(task), seed=seed, person="reactive", reactive_gains=gains)
    controller = FsmImpedanceController(load_controller_config(), body_weight_n=plant.body_weight)
    accepted, reason = controller.set_impedance(ImpedanceSet.from_array(PUBLISHED_IMPEDANCE))
    assert accepted, reason
    person = plant._person
    strikes, toe_offs = [], []
    previous = person.state[1]
    torque = 0.0
    for _ in range(int(round(seconds / plant.dt))):
        sample = plant.step(torque)
        torque = controller.step(sample)
        state = plant._person.state[1]
        if state is not previous:
            if state is LegState.STANCE:
                strikes.append(plant.t)
            elif state is LegState.SWING:
                toe_offs.append(plant.t)
            previous = state
        if plant.truth.fallen:
            break
    plant.close()
    strides, stances = [], []
    for start, end in zip(strikes[1:-1], strikes[2:], strict=False):  # the first stride is initiation
        inside = [t for t in toe_offs if start < t < end]
        if inside:
            strides.append(end - start)
            stances.append((inside[0] - start) / (end - start))
    return {"walked_s": plant.t, "stride_s": float(np.mean(strides)) if strides else math.nan,
            "stance": float(np.mean(stances)) if stances else math.nan, "strides": len(strides)}


def cost(walks: list[dict[str, float]], seconds: float) -> float:
    survived = np.mean([min(w["walked_s"] / seconds, 1.0) for w in walks])
    stride_err, stance_err = [], []
    for w in walks:
        if w["strides"] < 2:
            stride_err.append(1.0)
            stance_err.append(1.0)
            continue
        stride_err.append(min(1.0, abs(w["stride_s"] - STRIDE_TARGET_S) / STRIDE_TARGET_S))
        lo, hi = STANCE_RANGE
        stance_err.append(min(1.0, max(lo - w["stance"], w["stance"] - hi, 0.0) / 0.1))
    return float(1.0 - survived + 0.25 * np.mean(stride_err) + 0.25 * np.mean(stance_err))


def evaluate(gains: ReactiveGains, cases: list[tuple[str, str, int]], seconds: float
             ) -> tuple[float, list[dict[str, float]]]:
    walks = [walk_case(subject, task, seed, seconds, gains) for subject, task, seed in cases]
    return cost(walks, seconds), walks


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="checkpoint JSON (and .pkl beside it)")
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--cases", nargs="+", default=list(DEFAULT_CASES), help="subject:task:seed")
    parser.add_argument("--popsize", type=int, default=10)
    parser.add_argument("--sigma", type=float, default=1.0)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--start", type=Path, help="start from the best gains of this checkpoint JSON")
    args = parser.parse_args()
    cases = [(c.split(":")[0], c.split(":")[1], int(c.split(":")[2])) for c in args.cases]
    base = ReactiveGains(**json.loads(args.start.read_text())["gains"]) if args.start else ReactiveGains()
    state_path = args.out.with_suffix(".pkl")
    if state_path.exists():
        es, best = pickle.loads(state_path.read_bytes())
        print(f"resumed at generation {es.countiter}, best cost {best['cost']:.4f}", flush=True)
    else:
        es = cma.CMAEvolutionStrategy(np.zeros(len(SEARCH)), args.sigma,
                                      {"popsize": args.popsize, "seed": args.seed, "verbose": -9})
        score, walks = evaluate(base, cases, args.seconds)
        best = {"cost": score, "walks": walks, "gains": dataclasses.asdict(base), "x": [0.0] * len(SEARCH),
                "generation": 0, "cases": args.cases, "seconds": args.seconds}
        print(f"defaults: cost {score:.4f} walked {[round(w['walked_s'], 1) for w in walks]}", flush=True)
    while not es.stop():
        started = time.time()
        xs = es.ask()
        scores = []
        for x in xs:
            gains = gains_from(np.asarray(x), base)
            score, walks = evaluate(gains, cases, args.seconds)
            scores.append(score)
            if score < best["cost"]:
                best = {"cost": score, "walks": walks, "gains": dataclasses.asdict(gains),
                        "x": [*map(float, x)],
                        "generation": es.countiter + 1, "cases": args.cases, "seconds": args.seconds,
                        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
                args.out.write_text(json.dumps(best, indent=1))
        es.tell(xs, scores)
        state_path.write_bytes(pickle.dumps((es, best)))
        print(f"gen {es.countiter}: min {min(scores):.4f} median {np.median(scores):.4f} "
              f"best {best['cost']:.4f} "
              f"walked {[round(w['walked_s'], 1) for w in best['walks']]} ({time.time() - started:.0f} s)",
              flush=True)


if __name__ == "__main__":
    main()
