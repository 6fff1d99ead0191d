"""Closed-loop PICE tuning against the plant (fast in-process path, issue 4 test 4).

Two parts:

- the pipeline (plant -> controller -> features -> update loop -> policy bank ->
  queued impedance) on AB1 treadmill with ground-truth phases: cadence, samples,
  resets and determinism, measured on a short trial;
- issue test 4 itself: online PICE from a random and from an offline pre-trained
  policy, from random feasible initial impedance, 5 seeds, with the packaged
  targets and the seed's criteria. Measured result: it cannot pass against this
  plant, because no feasible initial impedance exists: the swing flexion peak of
  the plant is 58-61 deg for every impedance in the initial ranges (>= 55 deg for
  any impedance probed, SWF K up to 1 Nm/deg, C up to 0.1 Nms/deg), while the
  treadmill target is 50 deg, so the SWF peak error (+8 to +11 deg) is at or
  beyond the +-8 deg safety range and every update would reset the impedance.
  The test is marked ``xfail(strict=True, raises=RuntimeError)`` with that
  reason: it runs, fails with the feasibility error, fails for real on any other
  error, and turns red as soon as the plant or the targets change so that it
  passes. ``benchmarks/pice_closed_loop.py`` runs the full comparison (also with
  a diagnostic SWF target the plant can reach).

The controller is the ground-truth-phase reference (``detector="reference"``)
until the FSM's Dempster-Shafer detector walks the plant stably.
"""

from __future__ import annotations

import numpy as np
import pytest
from knee_fsm_ic.features import Targets, load_targets
from kneesim.tuning import (
    collect_samples,
    compare_initial_policies,
    comparison_table,
    random_feasible_impedance,
    run_trial,
)
from kneesim.walk import DEFAULT_IMPEDANCE
from pice_tuner.config import load_tuner_config
from pice_tuner.policy_bank import PolicyBank

CONFIG = load_tuner_config()
PACKAGED = load_targets("treadmill")
# Pipeline fixture only (not the issue's criterion): the packaged targets with the SWF
# peak target moved to what this plant reaches (59 deg), so that updates are applied
# instead of reset.
REACHABLE = Targets("treadmill", PACKAGED.peak_angle_deg + [0.0, 0.0, 9.0, 0.0],
                    PACKAGED.duration_fraction)


def test_trial_updates_every_five_strides_with_linked_samples_and_is_deterministic():
    n = 8
    runs = [run_trial("AB1", "treadmill", 3, PolicyBank(CONFIG, seed=3), DEFAULT_IMPEDANCE,
                      max_updates=n, detector="reference", targets=REACHABLE) for _ in range(2)]
    trial = runs[0]
    print(f"\n{n} updates: {trial.sim_time_s:.1f} s simulated in {trial.wall_time_s:.1f} s wall "
          f"({trial.sim_time_s / trial.wall_time_s:.1f}x real time)")
    assert trial.fell_at is None and trial.n_updates == n
    c = trial.counters
    # One settle stride at start-up and after every update, then a window of 4.
    assert c.strides == 5 * n and c.settle_skipped == n and c.windows_discarded == 0
    durations = np.diff([0.0] + [r.t for r in trial.updates])
    assert np.all((durations > 4.0) & (durations < 9.0))  # 5 strides of ~1.35 s
    resets = [r.reset for r in trial.updates]
    for k, r in enumerate(trial.updates):
        expected = 4 if k > 0 and not resets[k - 1] else 0
        assert len(r.samples) == expected
        if expected:
            prev = trial.updates[k - 1]
            for p, s in r.samples:
                np.testing.assert_allclose(s.x, prev.x[p])
                np.testing.assert_allclose(s.u, prev.u[p])
                np.testing.assert_allclose(s.x_next, r.x[p])
        if r.reset:
            np.testing.assert_allclose(r.impedance, DEFAULT_IMPEDANCE)
    assert np.isfinite(trial.samples().x_next).all()
    # Same seeds, same trial, bit for bit.
    np.testing.assert_array_equal([r.x for r in runs[0].updates], [r.x for r in runs[1].updates])
    np.testing.assert_array_equal([r.impedance for r in runs[0].updates],
                                  [r.impedance for r in runs[1].updates])


def test_packaged_targets_reset_every_update_from_the_walking_default():
    """With the packaged targets the SWF peak error is beyond the safety range at once."""
    trial = run_trial("AB1", "treadmill", 0, PolicyBank(CONFIG, seed=0), DEFAULT_IMPEDANCE,
                      max_updates=4, detector="reference")
    swf = np.array([r.errors[2, 0] for r in trial.updates])
    print(f"\nSWF peak error per update [deg]: {np.round(swf, 2)}")
    assert np.all(swf > CONFIG.loop.safety_peak_error_deg)
    assert all(r.reset for r in trial.updates) and len(trial.samples()) == 0


@pytest.mark.xfail(strict=True, raises=RuntimeError, reason=(
    "plant: SWF peak 58-61 deg for every initial impedance vs. the 50 deg treadmill target; "
    "the peak error is beyond the 0.75 x 8 deg start margin (and mostly the 8 deg safety "
    "range), so no feasible initial impedance exists and tuning cannot start"))
def test_issue4_pretrained_needs_fewer_updates_than_random():
    seeds = [0, 1, 2, 3, 4]
    # Fails fast here if no feasible initial impedance exists (the measured case).
    for seed in seeds:
        random_feasible_impedance("AB1", "treadmill", seed, detector="reference", max_tries=15)
    data, _ = collect_samples("AB1", "treadmill", n_samples=105, seed=100)
    bank = PolicyBank(CONFIG, seed=0)
    bank.pretrain(data)
    rows = compare_initial_policies("AB1", "treadmill", seeds, bank, detector="reference",
                                    progress=print)
    print("\n" + comparison_table(rows))
    pre = [r.pretrained for r in rows]
    rnd = [r.random for r in rows]
    assert sum(t.success for t in pre) >= 4 and sum(t.success for t in rnd) >= 4
    assert np.mean([t.n_updates for t in pre]) < np.mean([t.n_updates for t in rnd])
