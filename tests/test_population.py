"""Issue 23, item 1: a virtual population sampled from stated distributions.

The sampler (``gait_sim.population``, ``kneesim subjects sample``) draws subjects
from ``config/population.yaml`` and validates every draw with the loader of the
shipped subjects. What is checked: determinism per seed (and per index, whatever
``n`` is), that the draws follow the stated distributions, that every
distribution states its source, that a draw the subject schema refuses is an
error naming the file and the field, and that a sampled population of three
walks and tunes.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from gait_sim.population import POPULATION_PATH, load_population, sample_subjects, write_subjects
from gait_sim.subject import load_subject
from kneesim_core.config import ConfigError

from kneesim import cli


def test_draws_are_deterministic_per_seed_and_index():
    assert sample_subjects(5, 1, "tf")[:3] == sample_subjects(3, 1, "tf")
    assert sample_subjects(3, 1, "tf") != sample_subjects(3, 2, "tf")
    assert sample_subjects(3, 1, "ab") != sample_subjects(3, 1, "tf")
    names = [s["name"] for s in sample_subjects(3, 7, "ab")]
    assert names == ["ABs7n000", "ABs7n001", "ABs7n002"]


def test_draws_follow_the_stated_distributions():
    population = load_population()
    tf = population.kinds["tf"]
    drawn = sample_subjects(400, 0, "tf")
    height = np.array([s["body"]["height_m"] for s in drawn])
    mass = np.array([s["body"]["mass_kg"] for s in drawn])
    limb = np.array([s["residual_limb"]["length_fraction"] for s in drawn])
    stiffness = np.array([s["prosthesis"]["ankle_stiffness_nm_per_rad"] for s in drawn])
    male = np.array([": male," in s["description"] for s in drawn])
    # Share of men and mean height per sex (SE of the mean: about 0.6 cm).
    assert abs(male.mean() - tf.male_fraction.value) < 0.07
    assert abs(height[male].mean() - tf.height_m.male.mean) < 0.015
    assert abs(height[~male].mean() - tf.height_m.female.mean) < 0.025
    bmi = mass / height**2
    assert bmi.min() >= tf.bmi_kg_m2.female.low - 0.1 and bmi.max() <= tf.bmi_kg_m2.male.high + 0.1
    assert limb.min() >= tf.residual_limb_length_fraction.low
    assert limb.max() <= tf.residual_limb_length_fraction.high
    assert np.ptp(limb) > 0.8 * (tf.residual_limb_length_fraction.high - tf.residual_limb_length_fraction.low)
    per_kg = stiffness / mass
    assert per_kg.min() >= tf.ankle_stiffness_nm_per_rad_per_kg.low - 0.05
    assert per_kg.max() <= tf.ankle_stiffness_nm_per_rad_per_kg.high + 0.05
    # Able-bodied subjects keep the whole thigh and the adapter's socket.
    ab = sample_subjects(20, 0, "ab")
    assert {s["residual_limb"]["length_fraction"] for s in ab} == {1.0}
    assert {s["residual_limb"]["kind"] for s in ab} == {"able_bodied_adapter"}


def test_every_draw_is_validated_like_a_shipped_subject(tmp_path):
    written = write_subjects(sample_subjects(6, 3, "tf"), tmp_path)
    assert [p.name for p, _ in written] == [f"TFs3n{i:03d}.yaml" for i in range(6)]
    for path, subject in written:
        assert load_subject(path) == subject  # the shipped subjects' loader reads it back
        assert subject.residual_limb.kind == "transfemoral"
        assert subject.prosthesis.ankle_damping_nms_per_rad == 4.0  # fixed as the shipped ones


def test_a_draw_the_subject_schema_refuses_is_an_error_naming_file_and_field(tmp_path):
    data = yaml.safe_load(POPULATION_PATH.read_text())
    data["kinds"]["ab"]["device_mass_kg"] = {"dist": "uniform", "low": 10.5, "high": 12.0,
                                             "source": "a test: heavier than the schema allows"}
    bad = tmp_path / "population.yaml"
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"ABs0n000\.yaml: prosthesis\.device_mass_kg"):
        write_subjects(sample_subjects(2, 0, "ab", load_population(bad)), tmp_path / "out")
    assert list((tmp_path / "out").iterdir()) == []  # the refused draw is not left as a subject
    # A distribution without its source is refused when the population is loaded.
    del data["kinds"]["ab"]["device_mass_kg"]["source"]
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="source"):
        load_population(bad)


def test_cli_samples_writes_and_refuses_bad_arguments(tmp_path, capsys):
    out = tmp_path / "tf"
    assert cli.main(["subjects", "sample", "--n", "3", "--seed", "2", "--kind", "tf", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == [f"TFs2n{i:03d}.yaml" for i in range(3)]
    assert "3 subjects (tf, seed 2)" in capsys.readouterr().out
    assert cli.main(["subjects", "sample", "--n", "0", "--kind", "ab", "--out", str(tmp_path / "x")]) == 2
    assert "n must be at least 1" in capsys.readouterr().err


def test_a_sampled_population_of_three_walks_and_tunes_a_few_updates(tmp_path):
    """Acceptance (issue 23): three sampled transfemoral subjects get a safe start of their own
    (target-free: they walk without a fall, invalid strides or safe mode) and tune 2 updates.
    Short walks and few updates keep this a CI test; benchmarks/pice_population.py runs more."""
    from kneesim.sim.subject_start import subject_start
    from kneesim.sim.tuning import run_trial
    from pice_tuner.config import load_tuner_config
    from pice_tuner.policy_bank import PolicyBank
    from pice_tuner.update_loop import END_REASONS

    config = load_tuner_config()
    for path, subject in write_subjects(sample_subjects(3, 1, "tf"), tmp_path):
        start, checks = subject_start(str(path), "treadmill", seed=1, detector="ds", strides=4)
        assert checks[-1].accepted and checks[-1].reason is None
        trial = run_trial(str(path), "treadmill", 1, PolicyBank(config, seed=1), start, max_updates=2,
                          detector="ds", config=config)
        print(f"\n{subject.name} ({subject.body.mass_kg} kg, limb {subject.residual_limb.length_fraction}): "
              f"start stance x{checks[-1].stance_scale:g}, {trial.n_updates} updates, ended "
              f"{trial.end_reason}: {trial.end_message}; peak errors [deg] "
              f"{trial.updates[0].errors[:, 0].round(1).tolist()}")
        assert trial.fell_at is None
        assert trial.end_reason in END_REASONS and trial.end_message
        # Tuned for 2 updates, unless the start, safe to walk, is outside the targets' safety range.
        assert trial.n_updates == 2 or (trial.end_reason == "infeasible" and trial.n_updates == 1)
