"""CMA-ES over the reflex person's gains, scored on physiology and survival only (issue 19).

Each candidate :class:`gait_sim.reflex.ReflexGains` walks the FSM controller (DS detector) at
knee_fsm_ic.factory.PUBLISHED_IMPEDANCE in each case of ``--cases`` (subject, task, noise seed) for up
to ``--seconds``. Its cost (lower is better) is

    (1 - mean over cases of the fraction of the walk survived times min(1, speed / v))
    + (1 - mean over cases of min(1, alternating steps / (2 * seconds / T(v))))
    + 0.25 * mean over cases of min(1, |stride - T(v)| / T(v))
    + 0.25 * mean over cases of min(1, distance of the prosthetic stance fraction from 0.58-0.70 / 0.1)
    + 0.25 * mean over cases of min(1, |mean forward speed - v| / v)

with v the task's speed (so that standing still scores as a fall) and T(v) the normative
stride time at that speed (gait_sim.subject.gait_timing, from normative-gait.md), the strides
and stances the prosthetic leg's from the person's own contact events (contacts and flights
under 50 ms are bounces). Alternating steps count the landings of a foot after the other
foot's (a search that only scores survival finds shuffles and hops first). A
case with fewer than two strides scores 1 on the stride and stance terms. Nothing about the
knee controller's features or PICE outcomes enters the cost.

One process (the machine is shared); it checkpoints after every generation: ``--out`` (JSON:
the best gains, their cost and per-case walks) and ``--out``.pkl (CMA-ES's state). Run it again
with the same ``--out`` to resume; ``--start`` another checkpoint's JSON to search around its
best gains. Gains are searched on a log scale (a coordinate unit multiplies by e^0.3), length
offsets and the lean reference additively.

Run: timeout 900 .venv/bin/python benchmarks/fit_reflex_person.py --out /tmp/fit_reflex.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
from gain_search import search
from gait_sim.plant import Plant
from gait_sim.reflex import ReflexGains
from gait_sim.subject import gait_timing, load_subject, load_task
from knee_fsm_ic.controller import FsmImpedanceController
from knee_fsm_ic.factory import PUBLISHED_IMPEDANCE
from knee_fsm_ic.impedance import ImpedanceSet
from knee_fsm_ic.settings import load_controller_config

STANCE_RANGE = (0.58, 0.70)  # issue 19's acceptance
MIN_CONTACT_S = 0.05  # shorter contacts and flights are bounces
LOG_STEP = 0.3  # a coordinate unit multiplies a gain by e^0.3
# Searched fields: (name, additive step or None for a log-scale gain).
SEARCH = (
    ("sol_force", None), ("gas_force", None), ("vas_force", None), ("vas_pre", None),
    ("vas_double_support", None), ("ta_length", None), ("ta_length_off", 0.05), ("sol_ta", None),
    ("trunk_kp", None), ("trunk_kd", None), ("lean_ref", 0.05), ("hip_pre", None), ("swing_init", None),
    ("hfl_length", None), ("hfl_length_off", 0.05), ("hfl_lean", None), ("ham_hfl", None),
    ("ham_hfl_off", 0.05), ("ham_force", None), ("glu_force", None),
)
DEFAULT_CASES = ("AB1:level_ground:0", "TF1:level_ground:0", "AB1:treadmill:0")


def gains_from(x: np.ndarray, base: ReflexGains) -> ReflexGains:
    """The gains at CMA-ES coordinate ``x`` (shape (len(SEARCH),)) around ``base``."""
    values = {}
    for xi, (name, step) in zip(x, SEARCH, strict=True):
        value = getattr(base, name)
        values[name] = float(value + step * xi if step is not None else value * math.exp(LOG_STEP * xi))
    return dataclasses.replace(base, **values)


def _debounced(events: list[tuple[float, bool]]) -> list[tuple[float, bool]]:
    """Contact events (time, on) without bounces: a contact or flight under MIN_CONTACT_S."""
    kept: list[tuple[float, bool]] = []
    for t, on in events:
        if kept and kept[-1][1] != on and t - kept[-1][0] < MIN_CONTACT_S:
            kept.pop()
        elif not kept or kept[-1][1] != on:
            kept.append((t, on))
    return kept


def walk_case(subject: str, task: str, seed: int, seconds: float, gains: ReflexGains) -> dict[str, float]:
    """Walk one case; seconds survived, mean forward speed and the prosthetic leg's mean
    stride [s] and stance fraction."""
    plant = Plant(load_subject(subject), load_task(task), seed=seed, person="reflex", reflex_gains=gains)
    controller = FsmImpedanceController(load_controller_config(), body_weight_n=plant.body_weight)
    accepted, reason = controller.set_impedance(ImpedanceSet.from_array(PUBLISHED_IMPEDANCE))
    assert accepted, reason
    person = plant._person
    events: list[list[tuple[float, bool]]] = [[], []]  # (sound, prosthetic) contact changes
    previous = list(person.contact)
    torque = 0.0
    for _ in range(int(round(seconds / plant.dt))):
        sample = plant.step(torque)
        torque = controller.step(sample)
        for leg in (0, 1):
            if person.contact[leg] != previous[leg]:
                previous[leg] = person.contact[leg]
                events[leg].append((plant.t, previous[leg]))
        if plant.truth.fallen:
            break
    x = plant._q[0]
    plant.close()
    landings = sorted((t, leg) for leg in (0, 1) for t, on in _debounced(events[leg]) if on)
    alternating = sum(1 for (_, a), (_, b) in zip(landings[:-1], landings[1:], strict=True) if a != b)
    kept = _debounced(events[1])
    strikes = [t for t, on in kept if on]
    toe_offs = [t for t, on in kept if not on]
    strides, stances = [], []
    for start, end in zip(strikes[1:-1], strikes[2:], strict=False):  # the first stride is initiation
        inside = [t for t in toe_offs if start < t < end]
        if len(inside) == 1:
            strides.append(end - start)
            stances.append((inside[0] - start) / (end - start))
    return {"walked_s": plant.t, "speed": x / plant.t,
            "stride_s": float(np.mean(strides)) if strides else math.nan,
            "stance": float(np.mean(stances)) if stances else math.nan, "strides": len(strides),
            "alternating_steps": alternating, "target_speed": plant.task.speed_m_s,
            "target_stride_s": gait_timing(plant.task.speed_m_s, plant.subject.gait.cadence_scale)[0]}


def cost(walks: list[dict[str, float]], seconds: float) -> float:
    survived = np.mean([min(w["walked_s"] / seconds, 1.0) * min(max(w["speed"] / w["target_speed"], 0.0), 1.0)
                        for w in walks])
    stepped = np.mean([min(1.0, w["alternating_steps"] * w["target_stride_s"] / (2.0 * seconds))
                       for w in walks])
    stride_err, stance_err, speed_err = [], [], []
    for w in walks:
        speed_err.append(min(1.0, abs(w["speed"] - w["target_speed"]) / w["target_speed"]))
        if w["strides"] < 2:
            stride_err.append(1.0)
            stance_err.append(1.0)
            continue
        stride_err.append(min(1.0, abs(w["stride_s"] - w["target_stride_s"]) / w["target_stride_s"]))
        lo, hi = STANCE_RANGE
        stance_err.append(min(1.0, max(lo - w["stance"], w["stance"] - hi, 0.0) / 0.1))
    errors = np.mean(stride_err) + np.mean(stance_err) + np.mean(speed_err)
    return float(2.0 - survived - stepped + 0.25 * errors)


def evaluate(gains: ReflexGains, cases: list[tuple[str, str, int]], seconds: float
             ) -> tuple[float, list[dict[str, float]]]:
    walks = [walk_case(subject, task, seed, seconds, gains) for subject, task, seed in cases]
    return cost(walks, seconds), walks


def _summary(walks: list[dict[str, float]]) -> str:
    return (f"walked {[round(w['walked_s'], 1) for w in walks]} speed {[round(w['speed'], 2) for w in walks]} "
            f"steps {[w['alternating_steps'] for w in walks]}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="checkpoint JSON (and .pkl beside it)")
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--cases", nargs="+", default=list(DEFAULT_CASES), help="subject:task:seed")
    parser.add_argument("--popsize", type=int, default=12)
    parser.add_argument("--sigma", type=float, default=1.0)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--start", type=Path, help="start from the best gains of this checkpoint JSON")
    args = parser.parse_args()
    cases = [(c.split(":")[0], c.split(":")[1], int(c.split(":")[2])) for c in args.cases]
    base = ReflexGains(**json.loads(args.start.read_text())["gains"]) if args.start else ReflexGains()
    search(lambda gains: evaluate(gains, cases, args.seconds), gains_from, base, len(SEARCH), args.out,
           sigma=args.sigma, popsize=args.popsize, seed=args.seed,
           record={"cases": args.cases, "seconds": args.seconds}, summary=_summary)


if __name__ == "__main__":
    main()
