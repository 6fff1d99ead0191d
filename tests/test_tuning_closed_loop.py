"""Closed-loop PICE tuning against the plant (fast in-process path, issue 4).

What runs here, with the FSM controller (Dempster-Shafer detection) and the
packaged treadmill targets:

- the pipeline (plant -> controller -> features -> update loop -> policy bank ->
  queued impedance) on AB1: cadence, linked samples, resets and determinism,
  measured on a short trial;
- that the controller configuration's impedance starts with every peak error
  inside the safety range, so tuning applies updates instead of resetting;
- one whole trial of Table I: online PICE from random policies reaches trial
  success (seed 1, about 40 s).

Issue test 4 itself (online PICE from random and from pre-trained policies,
5 seeds x 2 trials of up to 135 updates, about 13 minutes on two cores) is run
by ``benchmarks/pice_closed_loop.py --detector ds``, which prints the seed's
Table I and exits non-zero while it fails. Measured on 2026-12-18: success from
pre-trained policies on 4 of 5 seeds (64, 66, 63, 78 updates), from random ones
on 4 of 5 (82, 56, 114, 87); mean updates 81.2 against 94.8 (failures at 135).
"""

from __future__ import annotations

import numpy as np
from knee_fsm_ic.settings import load_controller_config
from kneesim.sim.tuning import random_feasible_impedance, run_trial
from pice_tuner.config import load_tuner_config
from pice_tuner.policy_bank import PolicyBank

# The calibrated preset (config/tuner-calibrated.yaml), whose action steps and exploration
# the trial-success test below was measured with; the seed preset is tuner.yaml.
CONFIG = load_tuner_config(preset="calibrated")
# The FSM's own starting impedance (config/controller.yaml), the one `kneesim launch` uses.
INITIAL = load_controller_config().impedance.to_set().as_array()


def test_trial_updates_every_five_strides_with_linked_samples_and_is_deterministic():
    n = 8
    runs = [run_trial("AB1", "treadmill", 3, PolicyBank(CONFIG, seed=3), INITIAL,
                      max_updates=n, detector="ds", config=CONFIG) for _ in range(2)]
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
            np.testing.assert_allclose(r.impedance, INITIAL)
    assert np.isfinite(trial.samples().x_next).all()
    # Same seeds, same trial, bit for bit.
    np.testing.assert_array_equal([r.x for r in runs[0].updates], [r.x for r in runs[1].updates])
    np.testing.assert_array_equal([r.impedance for r in runs[0].updates],
                                  [r.impedance for r in runs[1].updates])


def test_the_fsm_default_starts_inside_the_safety_range_and_updates_apply():
    """The packaged targets are reachable in peak: updates change the impedance, not reset it."""
    trial = run_trial("AB1", "treadmill", 0, PolicyBank(CONFIG, seed=0), INITIAL,
                      max_updates=4, detector="ds", config=CONFIG)
    errors = np.array([r.errors[:, 0] for r in trial.updates])  # peak errors [deg], (updates, 4)
    print(f"\npeak errors per update [deg]:\n{np.round(errors, 2)}")
    assert np.all(np.abs(errors) < CONFIG.loop.safety_peak_error_deg)
    assert not any(r.reset for r in trial.updates)
    assert not np.allclose(trial.updates[-1].impedance, INITIAL)  # the tuner moved it
    assert len(trial.samples()) == 4 * 3  # every phase, every transition after the first
    assert trial.end_reason == "cap" and "update cap of 4" in trial.end_message


def test_online_pice_from_random_policies_reaches_trial_success():
    """Seed 1 of Table I, the random start: all four phases reach 8 of 10 updates in the target set."""
    initial, _ = random_feasible_impedance("AB1", "treadmill", 1, detector="ds", config=CONFIG)
    trial = run_trial("AB1", "treadmill", 1, PolicyBank(CONFIG, 1), initial, max_updates=135,
                      detector="ds", config=CONFIG)
    print(f"\nseed 1 random: {trial.n_updates} updates, {trial.resets} resets, "
          f"phases updated online {trial.updated_phases}, {trial.wall_time_s:.0f} s wall")
    assert trial.fell_at is None and trial.success and trial.n_updates < 135
    assert trial.end_reason == "success" and trial.updates[-1].end_reason == "success"
    # Learning happened: at least one phase's policy was updated online before success.
    assert trial.updated_phases
    last = trial.updates[-1]
    assert last.phase_succeeded.all()
