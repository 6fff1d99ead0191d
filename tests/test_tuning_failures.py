"""Issue 23: the tuning loop's failure modes against the plant, and a sampled population tuning.

Each test reproduces one failure a new user met (the issue's list) on a short run:

1. a subject given as a path names the output files of ``tune`` and ``walk``
   by the subject's name (before: ``policy_/path/to/H1.yaml_...`` and a crash);
2. no feasible random initial impedance: the message names the subject, the
   refusals by kind and the closest candidate's measured peak errors per phase;
3. an initial impedance outside the safety bound ends the trial at the first
   update as ``infeasible``, with the phase and the error (before: reset to it
   at every update until the cap);
5. every trial states why it ended, in the summary and the experiment CSVs.

(4, a phase disappearing, is tested on synthetic strides in test_update_loop.py:
making the plant lose a phase needs a long tuning run.)
The targets are shifted to make a start unsafe or infeasible: that is cheaper
than finding a subject for whom the packaged targets are, and it is the same
measurement (peak error = feature - target).
"""

from __future__ import annotations

import shutil

import pytest
import yaml
from gait_sim.subject import CONFIG_DIR
from knee_fsm_ic.features import DEFAULT_TARGETS_PATH
from knee_fsm_ic.settings import load_controller_config
from kneesim.sim.tuning import random_feasible_impedance, run_trial
from pice_tuner.config import load_tuner_config
from pice_tuner.policy_bank import PolicyBank

from kneesim import cli

CONFIG = load_tuner_config()
INITIAL = load_controller_config().impedance.to_set().as_array()


@pytest.fixture
def subject_path(tmp_path):
    """AB1 copied into a nested folder, under a file name that is not its name."""
    data = yaml.safe_load((CONFIG_DIR / "subjects" / "AB1.yaml").read_text())
    data["name"] = "H1"
    path = tmp_path / "people" / "lab" / "h1-file.yaml"
    path.parent.mkdir(parents=True)
    path.write_text(yaml.safe_dump(data))
    return path


def shifted_targets(tmp_path, task: str, phase: int, shift_deg: float):
    """The packaged targets with one phase's peak target moved by ``shift_deg``: a targets YAML."""
    data = yaml.safe_load(DEFAULT_TARGETS_PATH.read_text())
    data["tasks"][task]["peak_angle_deg"][phase] += shift_deg
    path = tmp_path / "targets.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_a_subject_path_names_tune_and_walk_outputs_by_the_subject_name(tmp_path, subject_path):
    out = tmp_path / "tune"
    rc = cli.main(["tune", "--subject", str(subject_path), "--initial", "default", "--max-updates", "1",
                   "--out", str(out)])
    assert rc == 1  # one update is no success, but everything is saved
    names = sorted(p.name for p in out.iterdir())
    assert "policy_H1_treadmill_seed0.npz" in names and "samples_H1_treadmill_seed0.npz" in names
    assert "tune_errors_H1_treadmill_seed0.png" in names
    assert not any("yaml" in n or "people" in n for n in names)
    walked = tmp_path / "walk"
    assert cli.main(["walk", "--subject", str(subject_path), "--seconds", "3", "--out", str(walked)]) == 0
    assert sorted(p.name for p in walked.iterdir()) == ["features_H1_treadmill_ds.png",
                                                        "walk_H1_treadmill_ds.png"]
    shutil.rmtree(tmp_path / "people")


def test_no_feasible_random_start_says_why_with_the_measured_errors(tmp_path):
    # STF's target 20 deg above what any candidate reaches: every draw is refused on its first strides.
    targets = shifted_targets(tmp_path, "treadmill", 0, 20.0)
    with pytest.raises(RuntimeError) as error:
        random_feasible_impedance("AB1", "treadmill", 1, max_tries=2, targets_path=str(targets))
    message = str(error.value)
    print(f"\n{message}")
    assert message.startswith("no feasible initial impedance for AB1 on treadmill in 2 tries: "
                              "peak error in STF 2")
    assert "closest candidate: peak errors [deg] STF -" in message
    assert "in phase 0 (STF) beyond +-6.0 deg" in message


def test_an_unsafe_initial_impedance_is_refused_at_the_first_update(tmp_path, capsys):
    targets = shifted_targets(tmp_path, "treadmill", 0, 10.0)  # the default's STF error: about -10 deg
    out = tmp_path / "tune"
    rc = cli.main(["tune", "--initial", "default", "--detector", "ds", "--max-updates", "20",
                   "--targets", str(targets), "--out", str(out)])
    captured = capsys.readouterr()
    assert rc == 2
    assert "kneesim tune: refused: the initial impedance is not safe for this subject" in captured.err
    assert "in phase 0 (STF) outside +-8 deg" in captured.err
    summary = [line for line in captured.out.splitlines() if line.startswith("summary:")][0]
    assert "after 1 updates" in summary  # not 20 resets to the same unsafe start
    assert "ended: infeasible:" in captured.out
    assert (out / "policy_AB1_treadmill_seed0.npz").exists()  # what was recorded is kept


def test_trials_state_why_they_ended(tmp_path):
    from pice_tuner.update_loop import END_REASONS

    trial = run_trial("AB1", "treadmill", 0, PolicyBank(CONFIG, seed=0), INITIAL, max_updates=2,
                      detector="ds")
    assert trial.end_reason == "cap" and trial.n_updates == 2
    assert trial.end_message.startswith("update cap of 2 reached without success")
    assert trial.end_reason in END_REASONS and trial.updates[-1].end_reason == "cap"
    assert [r.end_reason for r in trial.updates[:-1]] == [""]
