"""Does the plant walk like a person with a prosthetic knee? Issue 19's acceptance numbers.

For each shipped subject and task, and for each person (``scripted``: the reference-stride
playback of gait_sim.human; ``reactive``: the physics-driven person of gait_sim.person;
``reflex``: the muscle-reflex person of gait_sim.reflex), walks the FSM controller
(Dempster-Shafer detector) at the person's default impedance (the FSM's configured one for the
scripted person, knee_fsm_ic.factory.PUBLISHED_IMPEDANCE for the reactive and reflex ones)
and prints, over the strides between true prosthetic heel strikes after the first two (noise
seed 0, or one row per seed of ``--seeds``, the task column then ``task:seed``):

- walked: seconds without a fall (goal 120); n, stride: strides measured, mean stride [s]
- stance: prosthetic stance fraction, mean (goal 0.58-0.70 every stride)
- toe-off: prosthetic knee at toe-off [deg] (goal >= 25)
- swing: swing peak [deg] and where [% cycle] (goal 45-65 deg at 66-76 %)
- stance max: stance flexion maximum [deg] and where [%] (goal 5-20 deg before 25 %)
- r, RMS: correlation and RMS [deg] of the mean knee curve against Schwartz et al. 2008
  (normative-gait.md; goal r >= 0.9, RMS <= 12 deg)
- GRF humps: the sound leg's two vertical GRF peaks [BW], median over its stances
  (goal 0.9-1.4 each)
- CV: stride-time coefficient of variation [%] (goal 1-5)
- tether: mean |horizontal force| of harness or handrail on the pelvis per stride [N]
- clearance: the prosthetic foot's lowest point in swing [mm], median over swings (the
  bottom of Bullet's bounding box, which includes its collision margin: <= 0 is a scuff)
- HS knee: the prosthetic knee at heel strike [deg], mean over the strides (no acceptance
  range; a knee that lands flexed puts the stance maximum at 0 % of the cycle)
- P GRF1: the prosthetic leg's first vertical GRF peak [BW], median over its stances (no
  acceptance range; normative-gait.md's able-bodied first peak is 1.09 BW): the load under which
  the stance knee yields or holds
- per stride: the largest stance-flexion maximum of a single stride (its own knee curve up to
  40 %) [deg], and the share of strides whose own maximum meets the goal (5-20 deg before
  25 %) [%]. The columns above judge the mean curve, which hides strides that alternate (a
  knee that yields to 38 deg in one stride and lands at 40 deg in the next averages to 20)

Strides run from true prosthetic heel strike to the next; a contact or flight shorter than
50 ms is taken for a bounce, not a step.

``--reactive-gains ab1_treadmill`` (``ab1_treadmill_swing``, ``treadmill``, ``both_tasks``,
``robust_treadmill``, ``soft_landing``, ``pre_swing_limit``, ``shared_trunk``, ``acceptance_weighted``,
``terminal_extension``, ``lift_hold``) walks the reactive person with gait_sim.person.AB1_TREADMILL_GAINS
(AB1_TREADMILL_SWING_GAINS, TREADMILL_GAINS, BOTH_TASKS_GAINS, ROBUST_TREADMILL_GAINS,
SOFT_LANDING_GAINS, SHARED_TRUNK_GAINS, ACCEPTANCE_WEIGHTED_GAINS, TERMINAL_EXTENSION_GAINS,
LIFT_HOLD_GAINS: CMA-ES searches; PRE_SWING_LIMIT_GAINS: SOFT_LANDING_GAINS with a pre-swing limit)
instead of its defaults;
``--reflex-gains searched`` the reflex person with gait_sim.reflex.SEARCHED_GAINS.

``--directions`` prints instead, per subject and task (reactive person), whether the person
reacts to the impedance in the physically expected direction (issue 19): the FSM's stride
features (knee_fsm_ic.features, strides 3 on, noise seeds ``--direction-seeds``, each walk
``--direction-seconds``) at knee_fsm_ic.factory.PUBLISHED_IMPEDANCE and with one parameter changed
by :data:`DIRECTIONS` (STF K up should lower the STF peak, SWF theta_e down lower the SWF
peak, SWE C up lengthen SWE), or the time of a fall.

Run: .venv/bin/python benchmarks/plant_physiology.py [--seconds 120] [--persons scripted reactive reflex]
     [--reactive-gains default|ab1_treadmill|ab1_treadmill_swing|treadmill|both_tasks|robust_treadmill|
                       soft_landing|pre_swing_limit|shared_trunk|acceptance_weighted|terminal_extension|
                       lift_hold]
     [--reflex-gains default|searched] [--seeds 0 1 2]
     [--directions [--direction-seconds 30] [--direction-seeds 0 1]]
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from gait_sim.person import (
    AB1_TREADMILL_GAINS,
    AB1_TREADMILL_SWING_GAINS,
    ACCEPTANCE_WEIGHTED_GAINS,
    BOTH_TASKS_GAINS,
    LIFT_HOLD_GAINS,
    PRE_SWING_LIMIT_GAINS,
    ROBUST_TREADMILL_GAINS,
    SHARED_TRUNK_GAINS,
    SOFT_LANDING_GAINS,
    TERMINAL_EXTENSION_GAINS,
    TREADMILL_GAINS,
    ReactiveGains,
)
from gait_sim.plant import PERSONS, Plant
from gait_sim.reflex import SEARCHED_GAINS
from gait_sim.subject import subject_names
from knee_fsm_ic.factory import PUBLISHED_IMPEDANCE
from knee_fsm_ic.features import average_features
from knee_fsm_ic.impedance import ImpedanceSet
from kneesim.sim.walk import WalkLog, walk

TASKS = ("treadmill", "level_ground")
REACTIVE_GAINS = {"default": None, "ab1_treadmill": AB1_TREADMILL_GAINS,
                  "ab1_treadmill_swing": AB1_TREADMILL_SWING_GAINS, "treadmill": TREADMILL_GAINS,
                  "both_tasks": BOTH_TASKS_GAINS, "robust_treadmill": ROBUST_TREADMILL_GAINS,
                  "soft_landing": SOFT_LANDING_GAINS, "pre_swing_limit": PRE_SWING_LIMIT_GAINS,
                  "shared_trunk": SHARED_TRUNK_GAINS, "acceptance_weighted": ACCEPTANCE_WEIGHTED_GAINS,
                  "terminal_extension": TERMINAL_EXTENSION_GAINS,
                  "lift_hold": LIFT_HOLD_GAINS}
REFLEX_GAINS = {"default": None, "searched": SEARCHED_GAINS}
SKIP_STRIDES = 2  # gait initiation, as a gait lab drops it
# Schwartz, Rozumalski and Trost 2008 (J Biomech 41:1639), mean knee flexion [deg] every 2 %
# of the gait cycle (shared/reference/normative-gait.md).
SCHWARTZ_KNEE_DEG = np.array([
    5.5, 7.9, 11.0, 14.4, 17.2, 18.9, 19.7, 19.6, 18.9, 18.0, 16.9, 15.7, 14.5, 13.2, 12.0, 10.8,
    9.8, 8.8, 7.9, 7.2, 6.8, 6.7, 7.1, 8.0, 9.5, 11.6, 14.4, 18.1, 22.6, 28.0, 34.1, 40.6, 47.0,
    52.5, 56.8, 59.4, 60.5, 60.0, 58.2, 55.0, 50.8, 45.5, 39.5, 32.9, 26.0, 19.0, 12.6, 7.5, 4.5,
    3.8, 5.2,
])
PERCENT = np.arange(0.0, 101.0, 2.0)
MIN_CONTACT_S = 0.05  # shorter contacts and flights are bounces, not steps


class ToeClearance:
    """The prosthetic foot's lowest point above the ground [m] in each swing (an ``on_step`` hook)."""

    def __init__(self) -> None:
        self.lowest: list[float] = []
        self._swing_low = math.inf
        self._in_swing = False

    def __call__(self, plant: Plant) -> None:
        truth = plant.truth
        if truth.stance:
            if self._in_swing and math.isfinite(self._swing_low):
                self.lowest.append(self._swing_low)
            self._in_swing, self._swing_low = False, math.inf
            return
        self._in_swing = True
        if plant.steps % 5 == 0:  # the AABB query costs a few us; 200 Hz resolves a swing
            self._swing_low = min(self._swing_low, plant.foot_bottom_height())


def _humps(grf: np.ndarray, body_weight: float) -> list[tuple[float, float]]:
    """The two peaks [BW] of each stance of a leg (``grf``: its vertical GRF [N] per sample): the
    maxima of the stance's first and second half."""
    loaded = grf > 20.0
    edges = np.flatnonzero(np.diff(loaded.astype(int)))
    humps = []
    for start, end in zip(edges[:-1], edges[1:], strict=False):
        if loaded[start + 1] and end - start > 100:
            stance = grf[start + 1:end + 1] / body_weight
            half = stance.size // 2
            humps.append((float(stance[:half].max()), float(stance[half:].max())))
    return humps[SKIP_STRIDES:]


def _debounced(strikes: np.ndarray, toe_offs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """True heel strikes and toe-offs without bounces: a contact or a flight shorter than
    :data:`MIN_CONTACT_S` is no step (the reactive person's prosthetic foot chatters)."""
    events = sorted([(t, 1) for t in strikes] + [(t, 0) for t in toe_offs])
    kept: list[tuple[float, int]] = []
    for t, kind in events:
        if kept and kept[-1][1] != kind and t - kept[-1][0] < MIN_CONTACT_S:
            kept.pop()  # the last event and this one were a bounce
        elif not kept or kept[-1][1] != kind:
            kept.append((t, kind))
    return (np.array([t for t, kind in kept if kind == 1]), np.array([t for t, kind in kept if kind == 0]))


def measure(log: WalkLog, plant: Plant, clearance: ToeClearance) -> dict[str, float]:
    t = np.asarray(log.t)
    knee = np.degrees(np.asarray(log.knee_angle))
    strikes, toe_offs = _debounced(np.asarray(log.heel_strikes), np.asarray(log.toe_offs))
    strikes = strikes[SKIP_STRIDES:]
    out = {"walked_s": log.fell_at if log.fell_at is not None else t[-1]}
    profiles, stance, toe_off_knee, landing_knee, durations, tether = [], [], [], [], [], []
    stride_max, stride_max_ok = [], []
    force = np.asarray(log.tether_force)
    for start, end in zip(strikes[:-1], strikes[1:], strict=False):
        inside = toe_offs[(toe_offs > start) & (toe_offs < end)]
        if inside.size != 1:
            continue
        grid = start + (end - start) * PERCENT / 100.0
        profiles.append(np.interp(grid, t, knee))
        own = profiles[-1][PERCENT <= 40]
        stride_max.append(float(own.max()))
        stride_max_ok.append(5.0 <= own.max() <= 20.0 and PERCENT[np.argmax(own)] < 25.0)
        stance.append((inside[0] - start) / (end - start))
        toe_off_knee.append(float(np.interp(inside[0], t, knee)))
        landing_knee.append(float(np.interp(start, t, knee)))
        durations.append(end - start)
        window = (t >= start) & (t < end)
        tether.append(float(np.abs(force[window]).mean()))
    out["strides"] = len(profiles)
    humps = _humps(np.asarray(log.grf_sound), plant.body_weight)
    out["hump1_bw"] = float(np.median([h[0] for h in humps])) if humps else math.nan
    out["hump2_bw"] = float(np.median([h[1] for h in humps])) if humps else math.nan
    prosthetic = _humps(np.asarray(log.grf_prosthetic), plant.body_weight)
    out["prosthetic_hump1_bw"] = float(np.median([h[0] for h in prosthetic])) if prosthetic else math.nan
    out["clearance_mm"] = 1e3 * float(np.median(clearance.lowest)) if clearance.lowest else math.nan
    if not profiles:
        return out
    mean = np.mean(profiles, axis=0)
    swing = PERCENT >= 50
    early = PERCENT <= 40
    out.update(
        stance=float(np.mean(stance)), stance_min=float(np.min(stance)), stance_max=float(np.max(stance)),
        toe_off_knee_deg=float(np.mean(toe_off_knee)),
        landing_knee_deg=float(np.mean(landing_knee)),
        swing_peak_deg=float(mean[swing].max()), swing_peak_pct=float(PERCENT[swing][np.argmax(mean[swing])]),
        stance_max_deg=float(mean[early].max()), stance_max_pct=float(PERCENT[early][np.argmax(mean[early])]),
        r=float(np.corrcoef(mean, SCHWARTZ_KNEE_DEG)[0, 1]),
        rms_deg=float(np.sqrt(np.mean((mean - SCHWARTZ_KNEE_DEG) ** 2))),
        stride_s=float(np.mean(durations)),
        cv_pct=100.0 * float(np.std(durations) / np.mean(durations)),
        tether_n=float(np.mean(tether)),
        stride_stance_max_deg=float(np.max(stride_max)),
        stride_stance_max_ok_pct=100.0 * float(np.mean(stride_max_ok)),
    )
    return out


COLUMNS = (("walked_s", "walked", "{:6.1f}"), ("strides", "n", "{:3d}"), ("stride_s", "stride", "{:6.2f}"),
           ("stance", "stance", "{:6.3f}"),
           ("toe_off_knee_deg", "TO knee", "{:7.1f}"), ("swing_peak_deg", "swing", "{:6.1f}"),
           ("swing_peak_pct", "at%", "{:4.0f}"), ("stance_max_deg", "st.max", "{:6.1f}"),
           ("stance_max_pct", "at%", "{:4.0f}"), ("r", "r", "{:5.2f}"), ("rms_deg", "RMS", "{:5.1f}"),
           ("hump1_bw", "GRF1", "{:5.2f}"), ("hump2_bw", "GRF2", "{:5.2f}"), ("cv_pct", "CV%", "{:5.1f}"),
           ("tether_n", "tether N", "{:8.1f}"), ("clearance_mm", "clear mm", "{:8.1f}"),
           ("landing_knee_deg", "HS knee", "{:7.1f}"), ("stride_stance_max_deg", "st.max/str", "{:10.1f}"),
           ("stride_stance_max_ok_pct", "ok%", "{:4.0f}"), ("prosthetic_hump1_bw", "P GRF1", "{:6.2f}"))


GOALS = {"walked_s": "120", "stance": ".58-.7", "toe_off_knee_deg": ">=25", "swing_peak_deg": "45-65",
         "swing_peak_pct": "66-76", "stance_max_deg": "5-20", "stance_max_pct": "<25", "r": ">=.9",
         "rms_deg": "<=12", "hump1_bw": ".9-1.4", "hump2_bw": ".9-1.4", "cv_pct": "1-5",
         "stride_stance_max_deg": "<=20", "stride_stance_max_ok_pct": "100"}


# (label, phase row, parameter column (K, theta_e, C), change, the feature it should move:
# (P or D, phase), the sign of that move) in knee_fsm_ic.factory.PUBLISHED_IMPEDANCE's units.
DIRECTIONS = (
    ("STF K +1 Nm/deg", 0, 0, 1.0, ("P", 0), -1),
    ("SWF theta_e -5 deg", 2, 1, -5.0, ("P", 2), -1),
    ("SWE C +0.005 Nms/deg", 3, 2, 0.005, ("D", 3), +1),
)


def directions(subject: str, task: str, seconds: float, seeds: list[int], gains: ReactiveGains | None) -> None:
    """Print the feature each of :data:`DIRECTIONS` should move, at the default and changed."""
    def features(impedance: np.ndarray, seed: int) -> tuple[dict[str, np.ndarray], float | None]:
        _, log = walk(subject, task, seconds, seed=seed, person="reactive",
                      impedance=ImpedanceSet.from_array(impedance), reactive_gains=gains)
        P, D, _ = average_features(log.strides[SKIP_STRIDES:])
        return {"P": P, "D": 100.0 * D}, log.fell_at

    base = {seed: features(PUBLISHED_IMPEDANCE, seed) for seed in seeds}
    for label, phase, column, change, (kind, feature_phase), sign in DIRECTIONS:
        impedance = PUBLISHED_IMPEDANCE.copy()
        impedance[phase, column] += change
        cells = []
        for seed in seeds:
            (before, fell_before), (after, fell) = base[seed], features(impedance, seed)
            if fell_before is not None or fell is not None:
                cells.append(f"seed {seed}: fell at {fell_before or fell:.1f} s")
                continue
            delta = after[kind][feature_phase] - before[kind][feature_phase]
            unit = "deg" if kind == "P" else "%"
            cells.append(f"seed {seed}: {before[kind][feature_phase]:.1f} -> {after[kind][feature_phase]:.1f} "
                         f"{unit} ({'expected' if delta * sign > 0 else 'WRONG'} direction)")
        print(f"{subject:4s} {task:12s} {label:22s} " + "; ".join(cells), flush=True)


def _cell(row: dict[str, float], key: str, fmt: str) -> str:
    width = len(fmt.format(0 if "d}" in fmt else 0.0))
    value = row.get(key, math.nan)
    if isinstance(value, float) and not math.isfinite(value):
        return "-".rjust(width)
    return fmt.format(value)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=120.0)
    parser.add_argument("--persons", nargs="+", choices=PERSONS, default=list(PERSONS))
    parser.add_argument("--subjects", nargs="+", default=subject_names())
    parser.add_argument("--tasks", nargs="+", choices=TASKS, default=list(TASKS))
    parser.add_argument("--reactive-gains", choices=REACTIVE_GAINS, default="default")
    parser.add_argument("--directions", action="store_true", help="the impedance-direction check instead")
    parser.add_argument("--direction-seconds", type=float, default=30.0)
    parser.add_argument("--direction-seeds", nargs="+", type=int, default=[0, 1])
    parser.add_argument("--reflex-gains", choices=REFLEX_GAINS, default="default")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0], help="noise seeds, one row each")
    args = parser.parse_args()
    if args.directions:
        for subject in args.subjects:
            for task in args.tasks:
                directions(subject, task, args.direction_seconds, args.direction_seeds,
                           REACTIVE_GAINS[args.reactive_gains])
        raise SystemExit(0)
    header = f"{'person':9s} {'subject':7s} {'task':12s} " + " ".join(
        f"{name:>{len(_cell({}, key, fmt))}s}" for key, name, fmt in COLUMNS)
    print(header)
    goals = (GOALS.get(key, "").rjust(len(_cell({}, key, fmt))) for key, _, fmt in COLUMNS)
    print(f"{'goal':30s} " + " ".join(goals))
    for person in args.persons:
        for subject in args.subjects:
            for task in args.tasks:
                for seed in args.seeds:
                    clearance = ToeClearance()
                    plant, log = walk(subject, task, args.seconds, seed=seed, person=person, on_step=clearance,
                                      reactive_gains=REACTIVE_GAINS[args.reactive_gains],
                                      reflex_gains=REFLEX_GAINS[args.reflex_gains])
                    row = measure(log, plant, clearance)
                    label = task if args.seeds == [0] else f"{task[:9]}:{seed}"
                    print(f"{person:9s} {subject:7s} {label:12s} "
                          + " ".join(_cell(row, key, fmt) for key, _, fmt in COLUMNS), flush=True)
