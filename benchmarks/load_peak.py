"""Where the prosthetic side's loading peak comes from, per subject and task.

The plant issue asks for a loading peak of 0.6-1.3 body weight per stride on
the prosthetic side. This walks each subject on each task
with the FSM controller's default impedance, or with ``--detector reference``
the reference controller on the ground-truth phases and its default impedance,
which is what tests/test_plant.py checks (``--seconds`` each, seed ``--seed``),
and prints, per stride of steady walking (the first two strides, gait
initiation, left out as in tests/test_plant.py) and then as medians:

- ``load``: the load cell's peak [BW], the quantity the plant test checks;
- ``ms``: when it comes, after the true heel strike [ms];
- ``grf``: the true vertical ground reaction force's peak on the prosthetic
  foot [BW];
- ``jump``: the true force's largest rise within one 1-ms step [BW], and when
  it comes [ms after heel strike]. A jump of several tenths of body weight in
  one step is a contact event of the model (a foot sphere touching down
  fast), not a body motion;
- ``both``: both feet's true vertical force when the load cell peaks [BW].
  Near 1 means weight moving from one leg to the other; well above 1 means
  the body landing hard on the leading leg;
- ``stance``: the prosthetic stance, true heel strike to true toe-off, as a
  fraction of the stride (tests/test_fsm_closed_loop.py checks it against the
  speed's), and the expected one.

Run: .venv/bin/python benchmarks/load_peak.py [--subjects AB1 ...] [--tasks treadmill ...]
"""

from __future__ import annotations

import argparse

import numpy as np
from gait_sim.subject import gait_timing, subject_names
from knee_fsm_ic.factory import CONTROLLERS
from kneesim.sim.walk import walk

TASKS = ("treadmill", "level_ground")
LOAD_LIMIT_BW = 1.3  # the plant issue's upper bound on the loading peak
JUMP_BW = 0.3  # a one-step rise of the true force above this is counted as a contact event


def stride_peaks(subject: str, task: str, seconds: float, seed: int,
                 detector: str = "ds") -> tuple[np.ndarray, float]:
    """One row per stride: load [BW], its ms after heel strike, grf [BW], jump [BW], its ms, both [BW],
    stance fraction; and the expected stance fraction."""
    plant, log = walk(subject, task, seconds, seed, detector=detector)
    if log.fell_at is not None:
        raise RuntimeError(f"{subject} fell on {task} at {log.fell_at:.2f} s")
    bw = plant.body_weight
    t = np.asarray(log.t)
    load = np.asarray(log.pylon_load) / bw
    grf = np.asarray(log.grf_prosthetic) / bw
    both = grf + np.asarray(log.grf_sound) / bw
    rows = []
    strikes, toe_offs = log.heel_strikes, np.asarray(log.toe_offs)
    for start, end in zip(strikes[2:-1], strikes[3:], strict=True):
        span = np.flatnonzero((t >= start) & (t < end))
        peak = span[np.argmax(load[span])]
        rise = np.diff(grf[span])
        jump = span[np.argmax(rise) + 1]
        toe_off = toe_offs[(toe_offs > start) & (toe_offs < end)]
        stance = (toe_off[0] - start) / (end - start) if toe_off.size == 1 else np.nan
        rows.append((load[peak], (t[peak] - start) * 1e3, grf[span].max(), rise.max(), (t[jump] - start) * 1e3,
                     both[peak], stance))
    expected = gait_timing(plant.task.speed_m_s, plant.subject.gait.cadence_scale)[1]
    return np.array(rows), expected


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--subjects", nargs="+", default=subject_names())
    parser.add_argument("--tasks", nargs="+", default=list(TASKS))
    parser.add_argument("--seconds", type=float, default=30.0, help="walk per subject and task [s]")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--detector", choices=CONTROLLERS, default="ds",
                        help="the FSM's detector, or reference: ground-truth phases (the plant test's)")
    parser.add_argument("--strides", action="store_true", help="print every stride, not just the medians")
    args = parser.parse_args()
    over = f">{LOAD_LIMIT_BW:g}"
    print(f"{'subject':8s} {'task':13s} {'strides':>7s} {'load BW':>8s} {'max':>5s} {over:>5s} {'ms':>5s} "
          f"{'grf BW':>7s} {'jump BW':>8s} {'jumps':>6s} {'ms':>5s} {'both BW':>8s} {'stance':>6s} {'exp':>5s}")
    for subject in args.subjects:
        for task in args.tasks:
            rows, expected = stride_peaks(subject, task, args.seconds, args.seed, args.detector)
            if args.strides:
                for row in rows:
                    print("  " + " ".join(f"{v:7.2f}" for v in row))
            median = np.nanmedian(rows, axis=0)
            print(f"{subject:8s} {task:13s} {len(rows):7d} {median[0]:8.2f} {rows[:, 0].max():5.2f} "
                  f"{np.sum(rows[:, 0] > LOAD_LIMIT_BW):5d} {median[1]:5.0f} {median[2]:7.2f} {median[3]:8.2f} "
                  f"{np.sum(rows[:, 3] > JUMP_BW):6d} {median[4]:5.0f} {median[5]:8.2f} {median[6]:6.3f} "
                  f"{expected:5.3f}", flush=True)


if __name__ == "__main__":
    main()
