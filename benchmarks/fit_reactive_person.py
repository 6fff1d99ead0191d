"""CMA-ES over the reactive person's gains, scored on physiology and survival only (issue 19).

Each candidate :class:`gait_sim.person.ReactiveGains` walks the FSM controller (DS detector)
at knee_fsm_ic.factory.PUBLISHED_IMPEDANCE in each case of ``--cases`` (subject, task, noise seed)
for up to ``--seconds``, through kneesim.sim.walk.walk, and each walk is measured by
benchmarks/plant_physiology.py's :func:`measure` (the acceptance numbers, one code for both).
Its cost (lower is better) is

    SURVIVAL_WEIGHT * (1 - mean fraction of the walk survived)
    + GAIT_WEIGHT * mean over cases of the mean of the gait terms below

Each gait term is a distance from issue 19's acceptance range (normative-gait.md for the
stride), in units of a typical miss, and none is capped, so a gait far from a person's is
always pulled towards one:

- stance: prosthetic stance fraction outside 0.58-0.70, per 0.1
- stride: |mean stride - 1.35 s| / 1.35 s (normative at 0.6 m/s)
- hump1, hump2: each sound-leg vertical GRF peak outside 0.9-1.4 BW, per 0.5 BW
- tether: mean |handrail force| per stride, per 5 % of body weight
- toe_off: prosthetic knee at toe-off below 25 deg, per 25 deg
- swing_peak, swing_at: swing peak outside 45-65 deg, per 20 deg; its timing outside
  66-76 % of the cycle, per 10 %
- stance_max: stance flexion maximum outside 5-20 deg, per 10 deg
- r, rms: the mean knee curve's correlation with Schwartz below 0.9, per 0.5; its RMS
  above 12 deg, per 12 deg
- cv: stride-time CV outside 1-5 %, per 5 % (without it the first search of this cost found
  irregular chattering steps: CV 50 %, strides of 0.13-0.69 stance)

A case with fewer than two measured strides scores NO_STRIDE_TERM on every gait term, more
than any measured gait does. Survival stays the dominant term: one of four cases falling
halfway costs 0.375, the whole gait term of AB1_TREADMILL_GAINS on AB1's treadmill (far from
every goal but the stride and its CV) 0.32. Nothing about the knee controller's features, PICE outcomes
or the seed's Table I enters the cost.

Once every case walks, survival leaves the gait little weight (at GAIT_WEIGHT 0.2 a prosthetic
stance of 0.54 instead of 0.58 costs 0.007 in a case, a fall at 19 of 20 s 0.15), and the
handrail's term (2.0-2.3 on the treadmill with SHARED_TRUNK_GAINS, its force not one of issue
19's acceptance ranges) outweighs every acceptance term there. ``--gait-weight W`` sets the gait
term's weight, ``--term-weight TERM=W`` multiplies one gait term (the keys of :func:`gait_terms`:
stride, tether, stance, hump1_bw, ...) before the mean; the defaults are the cost above.

The search runs in one process (the machine is shared) and checkpoints after every
generation: ``--out`` (JSON: the best gains, their cost, per-case walks and gait terms) and
``--out``.pkl (CMA-ES's state). Run it again with the same ``--out`` to resume;
``--start`` another checkpoint's JSON (or a named set of :data:`START_GAINS`) to search around
its best gains; ``--set NAME=VALUE`` changes a start value, ``--bound NAME=LO:HI`` the range a
searched gain is clipped to (e.g. to keep sound_hip_trunk_share within 0.7-0.8).

Run: timeout 900 .venv/bin/python benchmarks/fit_reactive_person.py --out /tmp/fit.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
from gain_search import search
from gait_sim.person import ReactiveGains
from kneesim.sim.walk import walk
from plant_physiology import REACTIVE_GAINS, ToeClearance, measure

STRIDE_TARGET_S = 1.35  # normative-gait.md, 0.6 m/s treadmill
SURVIVAL_WEIGHT, GAIT_WEIGHT = 3.0, 0.2
NO_STRIDE_TERM = 6.0  # a gait term of a case with fewer than two strides (stance's worst is 5.8)
# (measure()'s key, low, high, unit of a miss): distance outside [low, high] / unit.
GAIT_TERMS = (
    ("stance", 0.58, 0.70, 0.1),
    ("hump1_bw", 0.9, 1.4, 0.5),
    ("hump2_bw", 0.9, 1.4, 0.5),
    ("toe_off_knee_deg", 25.0, math.inf, 25.0),
    ("swing_peak_deg", 45.0, 65.0, 20.0),
    ("swing_peak_pct", 66.0, 76.0, 10.0),
    ("stance_max_deg", 5.0, 20.0, 10.0),
    ("r", 0.9, math.inf, 0.5),
    ("rms_deg", -math.inf, 12.0, 12.0),
    ("cv_pct", 1.0, 5.0, 5.0),
)
TETHER_UNIT_BW = 0.05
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
    ("residual_swing_lift", 0.1, 0.0, 0.6),
    ("residual_lift_s", 0.05, 0.0, 0.5),
    ("swing_knee_guard", 1.0, 0.0, 15.0),
    # From the defaults' inf it stays at 4.0, above every hip's strength (2.5 Nm/kg), where it does
    # not act: start from finite gains (--start) to search it. Searches before it, 24 gains.
    ("pre_swing_hip_limit", 0.4, 0.3, 4.0),
    # The sound leg's landing (gait_sim.person: loading response, late-swing knee damping).
    # Searches before them, 25 gains; from gains with loading_response_s 0 about half the draws
    # clip to 0, where the other four loading values do not act.
    ("loading_response_s", 0.03, 0.0, 0.3),
    ("loading_knee", 0.08, 0.0, 0.7),
    ("loading_knee_stiffness", 1.0, 0.5, 10.0),
    ("loading_knee_damping_time", 0.04, 0.02, 0.4),
    ("loading_ankle_stiffness", 1.5, 0.2, 15.0),
    ("late_swing_knee_damping_scale", 0.3, 0.5, 4.0),
    # Level ground without the handrail (issue 19; searches before them, 31 gains).
    ("lean_speed_gain", 0.05, 0.0, 0.5),
    ("sound_hip_trunk_share", 0.2, 0.0, 1.0),
    # From the defaults' inf it stays at 4.0 residual-hip strengths, where it does not act.
    ("sound_swing_hip_limit", 0.3, 0.3, 4.0),
    ("knee_guard_from", 0.05, 0.0, 0.5),
    # The vault's end at the prosthetic knee's extension (searches before it, 37 gains). From the
    # defaults' -inf it stays at -0.05 rad, where it does not act (the knee stops at 0): start
    # from a finite value (--set vault_end_knee=0.05) to search it.
    ("vault_end_knee", 0.05, -0.05, 0.5),
    # The residual lift held while the prosthetic shank still swings backward (searches before it,
    # 38 gains). From the defaults' 0 about half the draws clip to 0, where it does not act.
    ("residual_lift_hold_s", 0.05, 0.0, 0.3),
)
# The named sets the benchmarks walk (plant_physiology.py's --reactive-gains), one registry for all.
START_GAINS = {name: gains for name, gains in REACTIVE_GAINS.items() if gains is not None}
DEFAULT_CASES = ("AB1:treadmill:0", "AB1:treadmill:1", "AB1:treadmill:2", "TF1:treadmill:0")


def gains_from(x: np.ndarray, base: ReactiveGains,
               bounds: dict[str, tuple[float, float]] | None = None) -> ReactiveGains:
    """The gains at CMA-ES coordinate ``x`` (shape (len(SEARCH),)) around ``base``, each clipped
    to its :data:`SEARCH` range or to ``bounds[name]`` (low, high) where given."""
    values = {}
    for xi, (name, scale, lo, hi) in zip(x, SEARCH, strict=True):
        lo, hi = (bounds or {}).get(name, (lo, hi))
        values[name] = float(min(max(getattr(base, name) + scale * xi, lo), hi))
    return dataclasses.replace(base, **values)


def _assignment(text: str) -> tuple[str, str]:
    name, _, value = text.partition("=")
    if name not in {f.name for f in dataclasses.fields(ReactiveGains)} or not value:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE with NAME a ReactiveGains field, got {text!r}")
    return name, value


def walk_case(subject: str, task: str, seed: int, seconds: float, gains: ReactiveGains) -> dict[str, float]:
    """Walk one case with ``gains``; plant_physiology.measure()'s numbers, and body weight [N]."""
    clearance = ToeClearance()
    plant, log = walk(subject, task, seconds, seed=seed, person="reactive", on_step=clearance,
                      reactive_gains=gains)
    return {**measure(log, plant, clearance), "body_weight_n": plant.body_weight}


def gait_terms(walk: dict[str, float]) -> dict[str, float]:
    """The distances of one walk from issue 19's acceptance ranges (see the module docstring)."""
    if walk["strides"] < 2:
        return {key: NO_STRIDE_TERM for key in ("stride", "tether", *(t[0] for t in GAIT_TERMS))}
    terms = {"stride": abs(walk["stride_s"] - STRIDE_TARGET_S) / STRIDE_TARGET_S,
             "tether": walk["tether_n"] / walk["body_weight_n"] / TETHER_UNIT_BW}
    for key, low, high, unit in GAIT_TERMS:
        value = walk.get(key, math.nan)
        terms[key] = NO_STRIDE_TERM if not math.isfinite(value) else max(low - value, value - high, 0.0) / unit
    return terms


def cost(walks: list[dict[str, float]], seconds: float, gait_weight: float = GAIT_WEIGHT,
         term_weights: dict[str, float] | None = None) -> float:
    """The search's cost of ``walks`` (see the module docstring); ``term_weights`` multiplies the
    named gait terms (:func:`gait_terms`' keys; 1 for the others) before their mean."""
    survived = np.mean([min(w["walked_s"] / seconds, 1.0) for w in walks])
    weights = term_weights or {}
    gait = np.mean([np.mean([weights.get(key, 1.0) * term for key, term in gait_terms(w).items()])
                    for w in walks])
    return float(SURVIVAL_WEIGHT * (1.0 - survived) + gait_weight * gait)


def evaluate(gains: ReactiveGains, cases: list[tuple[str, str, int]], seconds: float,
             gait_weight: float = GAIT_WEIGHT, term_weights: dict[str, float] | None = None
             ) -> tuple[float, list[dict[str, float]]]:
    walks = [walk_case(subject, task, seed, seconds, gains) for subject, task, seed in cases]
    for w in walks:
        w["terms"] = gait_terms(w)
    return cost(walks, seconds, gait_weight, term_weights), walks


def _summary(walks: list[dict[str, float]]) -> str:
    return " ".join(f"{w['walked_s']:.1f}s/st{w.get('stance', math.nan):.2f}" for w in walks)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="checkpoint JSON (and .pkl beside it)")
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--cases", nargs="+", default=list(DEFAULT_CASES), help="subject:task:seed")
    parser.add_argument("--popsize", type=int, default=10)
    parser.add_argument("--sigma", type=float, default=1.0)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--gait-weight", type=float, default=GAIT_WEIGHT,
                        help="weight of the mean gait term (GAIT_WEIGHT by default); more gives the gait "
                        "terms weight against survival once every case walks")
    parser.add_argument("--term-weight", nargs="+", default=[], metavar="TERM=W",
                        help="multiply a gait term (stride, tether, stance, hump1_bw, ..., cv_pct) by W")
    parser.add_argument("--start", help="start from the best gains of this checkpoint JSON, or a "
                        f"named set: {', '.join(START_GAINS)}")
    parser.add_argument("--set", nargs="+", type=_assignment, default=[], metavar="NAME=VALUE",
                        help="start values instead of the start set's")
    parser.add_argument("--bound", nargs="+", type=_assignment, default=[], metavar="NAME=LO:HI",
                        help="clip a searched gain to [LO, HI] instead of its SEARCH range")
    args = parser.parse_args()
    searched = {name for name, *_ in SEARCH}
    bounds = {}
    for name, value in args.bound:
        lo, _, hi = value.partition(":")
        if name not in searched:
            parser.error(f"--bound {name}: not a searched gain")
        bounds[name] = (float(lo), float(hi))
    term_names = {"stride", "tether", *(t[0] for t in GAIT_TERMS)}
    term_weights = {}
    for text in args.term_weight:
        name, _, value = text.partition("=")
        if name not in term_names or not value:
            parser.error(f"--term-weight {text}: expected TERM=W, TERM one of {', '.join(sorted(term_names))}")
        term_weights[name] = float(value)
    cases = [(c.split(":")[0], c.split(":")[1], int(c.split(":")[2])) for c in args.cases]
    if args.start is None:
        base = ReactiveGains()
    elif args.start in START_GAINS:
        base = START_GAINS[args.start]
    else:
        base = ReactiveGains(**json.loads(Path(args.start).read_text())["gains"])
    base = dataclasses.replace(base, **{name: float(value) for name, value in args.set})
    search(lambda gains: evaluate(gains, cases, args.seconds, args.gait_weight, term_weights),
           lambda x, b: gains_from(x, b, bounds), base, len(SEARCH), args.out, sigma=args.sigma,
           popsize=args.popsize, seed=args.seed,
           record={"cases": args.cases, "seconds": args.seconds, "bounds": bounds,
                   "gait_weight": args.gait_weight, "term_weights": term_weights}, summary=_summary)


if __name__ == "__main__":
    main()
