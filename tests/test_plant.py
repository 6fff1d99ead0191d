"""Validation of the walking plant (issue 2), measured on the plant itself."""

from __future__ import annotations

import math

import numpy as np
import pytest
from gait_sim.human import HIP_PRE_SWING_GAIN, PRE_SWING_GAIN, HumanModel
from gait_sim.plant import Plant
from gait_sim.reference_gait import reference_gait
from gait_sim.subject import anthropometry, load_subject, load_task, subject_names
from knee_fsm_ic.factory import REFERENCE_IMPEDANCE
from knee_fsm_ic.features import average_features, load_targets
from knee_fsm_ic.impedance import ImpedanceSet
from kneesim.sim.tuning import random_feasible_impedance
from kneesim.sim.walk import stride_table, walk
from kneesim_core.config import ConfigError

SUBJECTS = ["AB1", "AB2", "TF1", "TF2"]
TASKS = ["treadmill", "level_ground"]
LOAD_PEAK_LIMIT_BW = 1.3  # the plant issue's upper bound on the loading peak


def test_shipped_subjects() -> None:
    assert subject_names() == SUBJECTS


@pytest.mark.parametrize("subject", SUBJECTS)
@pytest.mark.parametrize("task", TASKS)
def test_walks_sixty_seconds(subject: str, task: str) -> None:
    plant, log = walk(subject, task, seconds=60.0, seed=1, detector="reference")
    assert log.fell_at is None, f"{subject} fell at {log.fell_at} s"
    rows = stride_table(log, plant.body_weight)[1:]  # the first stride starts from rest
    durations = np.array([r["duration_s"] for r in rows])
    expected = plant.human.expected_stride_time(plant.task.speed_m_s)
    assert len(rows) >= 0.8 * 60.0 / expected
    # Every stride within 10 % of the cadence the speed asks for (no missed or doubled step),
    # centred on it, and scattered as the subject's variability says (its clock's coefficient
    # of variation, plus a little landing jitter and, on level ground, the speed drift).
    assert np.all(np.abs(durations / expected - 1.0) < 0.10), (durations.min(), durations.max())
    assert abs(durations.mean() / expected - 1.0) < 0.03, (durations.mean(), expected)
    cv = plant.subject.gait.stride_time_cv
    assert np.std(durations) / expected < 1.5 * cv + 0.01, (np.std(durations) / expected, cv)
    # Every stride of steady walking loads the prosthesis with a loading peak of 0.6-1.3 BW.
    # The first two strides still carry the start from rest (on level ground they read
    # 1.45-1.6 and 1.3-1.45 BW), so, as a gait lab drops the steps of gait initiation, the
    # load is judged from the third stride on.
    peaks = np.array([r["load_peak_bw"] for r in rows[1:]])
    assert np.all(peaks > 0.6) and np.all(peaks < LOAD_PEAK_LIMIT_BW), (peaks.min(), peaks.max())


def _features(impedance: np.ndarray, seconds: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    _, log = walk("AB1", "treadmill", seconds, seed=2, impedance=ImpedanceSet.from_array(impedance),
                  detector="reference")
    assert log.fell_at is None
    P, D, n = average_features(log.strides[2:])
    assert n >= 10
    return P, D


@pytest.fixture(scope="module")
def default_features() -> tuple[np.ndarray, np.ndarray]:
    return _features(REFERENCE_IMPEDANCE)


def test_default_impedance_reaches_the_targets(default_features) -> None:
    """Reachability: the documented default set puts all four peaks within the tolerance."""
    P, _ = default_features
    targets = load_targets("treadmill")
    print("P", P, "targets", targets.peak_angle_deg)
    assert np.all(np.abs(P - targets.peak_angle_deg) <= 1.5), P - targets.peak_angle_deg


def test_random_initial_impedances_start_a_few_degrees_up_to_the_safety_bound() -> None:
    """The documented initial range (ControllerConfig.initial_ranges): as in the seed's trials,
    starts a few degrees off target, the worst up to near the +-8 deg safety bound."""
    worst = []
    for seed in range(4):
        _, checks = random_feasible_impedance("AB1", "treadmill", seed)
        peak_errors = checks[-1].errors[:, 0]
        print(seed, f"{len(checks)} draws, peak errors {np.round(peak_errors, 1)}")
        assert np.all(np.abs(peak_errors) <= 8.0)
        worst.append(np.abs(peak_errors).max())
    assert np.median(worst) >= 2.0 and max(worst) >= 4.0, worst


def test_stance_flexion_responds_to_stf_stiffness(default_features) -> None:
    base_P, base_D = default_features
    stiff = REFERENCE_IMPEDANCE.copy()
    stiff[0, 0] *= 1.5  # STF stiffness +50 %
    P, D = _features(stiff)
    print("STF K +50 %: P_STF", base_P[0], "->", P[0], "D_STF", base_D[0], "->", D[0])
    assert base_P[0] - P[0] >= 1.5
    assert base_D[0] - D[0] >= 0.005  # the stiffer knee also stops flexing sooner


def test_swing_flexion_responds_to_swf_impedance(default_features) -> None:
    base_P, base_D = default_features
    soft = REFERENCE_IMPEDANCE.copy()
    soft[2, [0, 2]] *= 0.5  # SWF stiffness and damping halved
    P, D = _features(soft)
    print("SWF K, C -50 %: P_SWF", base_P[2], "->", P[2], "D_SWF", base_D[2], "->", D[2])
    assert P[2] - base_P[2] >= 1.5
    assert D[2] - base_D[2] >= 0.005  # the softer knee flexes for longer


def test_same_seed_same_trace_bit_for_bit() -> None:
    traces = []
    for _ in range(2):
        _, log = walk("TF1", "level_ground", seconds=5.0, seed=7, detector="reference")
        traces.append(log.arrays())
    for name in traces[0]:
        assert np.array_equal(traces[0][name], traces[1][name]), name
    _, other = walk("TF1", "level_ground", seconds=5.0, seed=8, detector="reference")
    assert not np.array_equal(traces[0]["knee_angle"], other.arrays()["knee_angle"])


def test_the_tabulated_drive_follows_the_reference_stride() -> None:
    """The per-stride table the 1 kHz loop reads is the re-timed, re-scaled reference."""
    subject = load_subject("AB1")
    human = HumanModel(subject, anthropometry(subject), np.random.default_rng(0))
    human.reset(0.0, speed=0.6)
    ref, stance, period = reference_gait(), human.stance_fraction, human.stride_time
    a, mean = human.excursion_scale, ref.thigh.a0
    for s in np.linspace(0.003, 0.997, 41):
        c = s * ref.toe_off / stance if s < stance else (
            ref.toe_off + (s - stance) * (1 - ref.toe_off) / (1 - stance))
        human.s = s
        prosthetic, sound = human.drive()
        thigh = mean + a * (ref.thigh.value(c) - mean) + human.lean
        shank = mean + a * (ref.shank.value(c) - mean) + human.lean
        assert prosthetic.hip == pytest.approx(thigh, abs=1e-4), s
        assert prosthetic.knee == pytest.approx(thigh - shank, abs=1e-4), s
        # Rates are per second: the angle's change as the clock runs, away from the warp's kink.
        if abs(s - stance) > 0.01:
            human.s = s + 1e-4
            ahead, _ = human.drive()
            assert prosthetic.hip_rate == pytest.approx((ahead.hip - prosthetic.hip) / (1e-4 * period),
                                                         rel=0.02, abs=0.01), s
        # The sound leg runs half a cycle ahead.
        human.s = (s + 0.5) % 1.0
        assert tuple(human.drive()[0]) == pytest.approx(tuple(sound), abs=1e-12)
    gains = []
    for s in np.linspace(0.0, 1.0, 1001, endpoint=False):
        human.s = s
        gains.append(human.drive()[0])
    assert min(g.pre_swing_gain for g in gains) == pytest.approx(PRE_SWING_GAIN, abs=1e-3)
    assert min(g.hip_pre_swing_gain for g in gains) == pytest.approx(HIP_PRE_SWING_GAIN, abs=1e-3)
    assert max(g.pull_off for g in gains) == pytest.approx(1.0, abs=1e-3)
    early_stance = gains[100]
    assert (early_stance.pre_swing_gain, early_stance.pull_off) == (1.0, 0.0)
    human.s = 1.0  # what a clock just below 0 becomes: (-1e-17) % 1.0 == 1.0
    wrapped = human.drive()[0]  # the angles of heel strike; rates change there (the warp's kink)
    assert (wrapped.hip, wrapped.knee, wrapped.ankle) == pytest.approx(
        (gains[0].hip, gains[0].knee, gains[0].ankle), abs=1e-9)


def test_non_finite_torque_is_rejected_and_counted() -> None:
    plant = Plant(load_subject("AB1"), load_task("treadmill"), seed=0)
    for value in (math.nan, math.inf, -math.inf):
        sample = plant.step(value)
        assert sample.knee_torque == 0.0
    assert plant.rejected_commands == 3
    sample = plant.step(500.0)
    assert sample.knee_torque == plant.torque_limit == 80.0
    plant.close()


def test_malformed_subject_names_the_field(tmp_path) -> None:
    good = (load_subject("AB1").model_dump())
    good["body"]["mass_kg"] = -3
    import yaml

    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(good))
    with pytest.raises(ConfigError, match=r"bad.yaml: body.mass_kg: Input should be greater"):
        load_subject(path)
    path.write_text("name: [unclosed")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_subject(path)
    with pytest.raises(ConfigError, match="unknown subject 'XY9'"):
        load_subject("XY9")
    with pytest.raises(ConfigError, match="speed_drift_sd_m_s"):
        from gait_sim.subject import Task
        from kneesim_core.config import validate_mapping

        validate_mapping(Task, {"kind": "treadmill", "speed_m_s": 0.6, "speed_drift_sd_m_s": 0.1})


def test_latency_histogram_percentiles_within_one_bin_in_constant_memory() -> None:
    from gait_sim.plant_node import LatencyHistogram

    histogram = LatencyHistogram(bin_s=1e-5, bins=20000)
    assert math.isnan(histogram.percentile_s(50)) and math.isnan(histogram.max_s)
    latencies = np.random.default_rng(0).gamma(4.0, 1.5e-4, 50_000)  # ~0.6 ms, a 1 kHz loop's
    latencies[:3] = [0.5, -1e-6, 0.25]  # beyond the last bin (counted there), a clock step back
    for latency in latencies:
        histogram.add(float(latency))
    for q in (50, 99):
        assert 0 <= histogram.percentile_s(q) - np.percentile(latencies, q) <= 1e-5 + 1e-12, q
    assert histogram.max_s == 0.5 and histogram.count == latencies.size
    assert len(histogram._counts) == 20000  # no growth with the number of samples
