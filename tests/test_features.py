"""Gait-cycle features, their targets and Winter's normative curve."""

from __future__ import annotations

from dataclasses import astuple

import numpy as np
import pytest
from gait_sim.subject import gait_timing, load_task
from knee_fsm_ic.features import (
    ReceivedStrides,
    StrideFeatureTracker,
    average_features,
    extract_features,
    load_targets,
    normative_knee_curve,
)
from knee_fsm_ic.impedance import Phase
from knee_fsm_ic.reference import synthetic_gait
from kneesim_core.config import ConfigError

WINTER_P = np.array([16.3, 5.2, 66.6, -3.0])
WINTER_D = np.array([0.14, 0.25, 0.32, 0.26])


def one_normative_cycle(
    bounds_percent: tuple[float, float, float] = (25.0, 61.0, 80.0),
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Winter's curve over a 1 s cycle at 1 kHz, labelled STF/STE/SWF/SWE at ``bounds_percent``.

    The default bounds put every feature point inside its phase: STF until 25 %
    (after the 14 % stance peak), STE until toe-off at 61 %, SWF until 80 %
    (after the 71 % swing peak), SWE until 100 %.
    """
    t = np.arange(1000) / 1000.0
    angle = normative_knee_curve()(100.0 * t)
    labels = np.searchsorted(np.array(bounds_percent) / 100.0, t, side="right")
    return t, angle, labels


def test_normative_curve_reproduces_the_stated_feature_points() -> None:
    curve = normative_knee_curve()
    percent, angle = curve.extrema()
    np.testing.assert_allclose(angle, WINTER_P, atol=0.1)
    np.testing.assert_allclose(percent, [14.0, 39.0, 71.0, 97.0], atol=0.5)
    # The interpolant passes through every tabulated point but the 100 % one,
    # which takes the 0 % value for periodicity.
    np.testing.assert_allclose(curve(curve.percent[:-1]), curve.angle_deg[:-1], atol=1e-9)
    assert curve(100.0) == pytest.approx(curve(0.0))
    assert curve(137.0) == pytest.approx(curve(37.0))


def test_features_of_the_normative_cycle() -> None:
    t, angle, labels = one_normative_cycle()
    features = extract_features(t, angle, labels, t_end=1.0)
    assert features.valid, features.reason
    P, D = features.arrays()
    np.testing.assert_allclose(P, WINTER_P, atol=0.5)
    # Feature times are first arrivals within 0.2 deg of the extremum: on this smooth curve
    # [0.128, 0.251, 0.319, 0.266], against [0.137, 0.256, 0.315, 0.263] for the extremal samples.
    np.testing.assert_allclose(D, WINTER_D, atol=0.015)
    np.testing.assert_allclose(extract_features(t, angle, labels, plateau_tolerance_deg=0.0).arrays()[1],
                               WINTER_D, atol=0.007)
    assert features.duration_s == pytest.approx(1.0)
    # t_end defaults to one sample interval after the last sample.
    assert extract_features(t, angle, labels).duration_s == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("edit", "reason"),
    [
        (lambda lab: np.where(lab == Phase.SWF, Phase.STE, lab), "missing phase(s): SWF"),
        (lambda lab: np.where(lab == Phase.STF, Phase.SWE, lab), "missing phase(s): STF"),
        (lambda lab: np.r_[lab[:500], lab[500:][::-1]], "phases out of order"),
        (lambda lab: np.where(np.arange(lab.size) == 700, -1, lab), "unlabelled"),
    ],
)
def test_malformed_cycle_is_invalid_and_never_averaged(edit, reason: str) -> None:
    t, angle, labels = one_normative_cycle()
    good = extract_features(t, angle, labels)
    bad = extract_features(t, angle, edit(labels))
    assert not bad.valid
    assert reason in bad.reason
    P, D, n_valid = average_features([good, bad, good])
    assert n_valid == 2
    np.testing.assert_allclose(P, good.arrays()[0])
    np.testing.assert_allclose(D, good.arrays()[1])


def test_implausible_duration_is_invalid() -> None:
    t, angle, labels = one_normative_cycle()
    short = extract_features(t * 0.2, angle, labels)
    assert not short.valid
    assert "cycle duration" in short.reason
    P, _, n_valid = average_features([short])
    assert n_valid == 0
    assert np.isnan(P).all()


def test_streaming_tracker_matches_the_batch_function() -> None:
    gait = synthetic_gait(12, seed=3)
    angle = np.degrees(gait.true_knee_angle)
    # Label each stride's phases at its true events, with the extrema safely inside.
    index = np.searchsorted(gait.heel_strikes, gait.t, side="right") - 1
    x = (gait.t - gait.heel_strikes[index]) / np.diff(gait.heel_strikes)[index]
    labels = np.searchsorted([0.25, 0.62, 0.8], x, side="right")
    labels[(index == 5) & (labels == Phase.SWF)] = Phase.STE  # stride 5 misses SWF
    labels[(index == 8) & (x > 0.9)] = -1  # stride 8 ends in safe mode

    tracker = StrideFeatureTracker()
    streamed = [
        f
        for ti, ai, li in zip(gait.t.tolist(), angle.tolist(), labels.tolist(), strict=True)
        if (f := tracker.update(ti, ai, Phase(li) if li >= 0 else None)) is not None
    ]
    starts = np.flatnonzero((labels[1:] == Phase.STF) & (labels[:-1] != Phase.STF)) + 1
    batch = [
        extract_features(gait.t[a:b], angle[a:b], labels[a:b], t_end=float(gait.t[b]))
        for a, b in zip(starts[:-1], starts[1:], strict=True)
    ]
    # The first stride starts at the first sample, which is no heel strike; the last
    # stride is not closed by a following heel strike.
    assert len(streamed) == len(batch) == 10
    for s, b in zip(streamed, batch, strict=True):
        np.testing.assert_equal(astuple(s), astuple(b))  # NaN-aware equality
    assert [s.valid for s in streamed] == [i not in (5, 8) for i in range(1, 11)]
    P, D, n_valid = average_features(streamed)
    assert n_valid == 8
    np.testing.assert_allclose(P, WINTER_P, atol=0.5)
    np.testing.assert_allclose(D, WINTER_D, atol=0.015)


def _labelled_gait(strides: int, seed: int) -> tuple[list[float], list[float], list[Phase]]:
    gait = synthetic_gait(strides, seed=seed)
    index = np.searchsorted(gait.heel_strikes, gait.t, side="right") - 1
    x = (gait.t - gait.heel_strikes[index]) / np.diff(gait.heel_strikes)[index]
    labels = np.searchsorted([0.25, 0.62, 0.8], x, side="right")
    return gait.t.tolist(), np.degrees(gait.true_knee_angle).tolist(), [Phase(li) for li in labels.tolist()]


def test_received_strides_measure_gaps_and_restarts_instead_of_averaging_them_in() -> None:
    """A subscriber's stream (issue 26's start-up race: the update node missed the first stride,
    and every update of the run differed from the fast path's): a complete stream gives the
    tracker's strides exactly; a gap beyond max_gap_s voids the stride it falls in, a shorter
    one is only counted; the stream starting again voids the stride in progress."""
    t, angle, phase = _labelled_gait(8, seed=4)
    tracker = StrideFeatureTracker()
    reference = [f for sample in zip(t, angle, phase, strict=True) if (f := tracker.update(*sample))]

    def received(keep, times=t) -> tuple[ReceivedStrides, list, list[str]]:
        stream, strides, notices = ReceivedStrides(max_gap_s=0.02), [], []
        for i, sample in enumerate(zip(times, angle, phase, strict=True)):
            if keep(i):
                stride, notice = stream.update(*sample)
                strides += [stride] if stride else []
                notices += [notice] if notice else []
        return stream, strides, notices

    stream, strides, notices = received(lambda i: True)
    assert [astuple(s) for s in strides] == [astuple(s) for s in reference] and notices == []
    assert stream.first_t == t[0] and stream.samples_missed == 0 == stream.strides_discarded

    # 5 samples (5 ms) lost in the middle of stride 3: counted, the stride kept.
    dt = t[1] - t[0]
    mid = int((reference[3].t_start + 0.5) / dt)
    stream, strides, notices = received(lambda i: not mid <= i < mid + 5)
    assert stream.samples_missed == 5 and stream.strides_discarded == 0 and len(strides) == len(reference)
    assert notices == [f"5 samples missed between t = {t[mid - 1]:.3f} and {t[mid + 5]:.3f} s"]

    # 50 ms lost in stride 3: that stride is void, and the next one starts at the next heel strike.
    stream, strides, notices = received(lambda i: not mid <= i < mid + 50)
    assert stream.samples_missed == 50 and stream.strides_discarded == 1
    assert [s.t_start for s in strides] == [s.t_start for s in reference if s.t_start != reference[3].t_start]
    assert notices[0].endswith("the stride in progress is discarded")

    # The plant restarted in stride 3: time starts again from 0; the stride in progress is void.
    restart = int((reference[3].t_start + 0.3) / dt)
    again = t[:restart] + [ti - t[restart] for ti in t[restart:]]
    stream, strides, notices = received(lambda i: True, again)
    assert stream.restarts == 1 and stream.strides_discarded == 1 and stream.samples_missed == 0
    kept = reference[:3] + reference[4:]
    assert [s.duration_s for s in strides] == [s.duration_s for s in kept]
    assert [s.t_start for s in strides][:3] == [s.t_start for s in reference][:3]
    assert "the stream restarted" in notices[0]

    # Forged stamps (the graph's fuzz test): a sample 1e300 s after the last is a gap, not a crash.
    stream = ReceivedStrides()
    stream.update(0.001, 0.0, Phase.STF)
    stream.update(0.002, 0.0, Phase.STF)
    assert stream.update(1e300, 0.0, Phase.STF)[1].endswith("the stride in progress is discarded")
    assert stream.samples_missed == 1e12 - 1


def _plateau_cycle(noise_deg: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A 1 s cycle whose STE extends the knee onto its stop at 0.42 and rests there until 0.62,
    with the potentiometer's noise; the other phases as Winter's curve."""
    t, angle, labels = one_normative_cycle(bounds_percent=(25.0, 62.0, 80.0))
    ste = labels == Phase.STE
    approach = np.clip((0.42 - t) / (0.42 - 0.25), 0.0, 1.0)  # 1 at the STF/STE boundary, 0 from 0.42 on
    angle = np.where(ste, angle[np.argmax(ste)] * approach, angle)
    return t, angle + np.random.default_rng(seed).normal(0.0, noise_deg, t.size), labels


def test_a_flat_extremum_is_timed_where_the_knee_reaches_it() -> None:
    """On the stop the lowest sample is the noise's choice; the first within 0.2 deg is not."""
    arrivals, lowest = [], []
    for seed in range(20):
        t, angle, labels = _plateau_cycle(noise_deg=0.05, seed=seed)
        arrivals.append(extract_features(t, angle, labels, t_end=1.0).peak_time_s[Phase.STE])
        lowest.append(extract_features(t, angle, labels, t_end=1.0, plateau_tolerance_deg=0.0)
                      .peak_time_s[Phase.STE])
    assert np.all(np.abs(np.array(arrivals) - 0.42) < 0.01), arrivals
    assert np.std(lowest) > 0.04  # spread over the 0.42-0.62 plateau
    # The feature angle stays the extremum itself.
    t, angle, labels = _plateau_cycle(noise_deg=0.05)
    assert extract_features(t, angle, labels).peak_angle_deg[Phase.STE] == angle[labels == Phase.STE].min()


@pytest.mark.parametrize("tolerance", [0.0, 0.1, 2.0])
def test_streaming_first_arrival_matches_the_batch_rule_on_noisy_plateaus(tolerance: float) -> None:
    t, angle, labels = _plateau_cycle(noise_deg=0.3, seed=4)
    t, angle, labels = np.r_[t, 1.0], np.r_[angle, 0.0], np.r_[labels, Phase.STF]  # closing heel strike
    tracker = StrideFeatureTracker(plateau_tolerance_deg=tolerance)
    tracker.update(-0.001, 0.0, Phase.SWE)
    streamed = [f for ti, ai, li in zip(t.tolist(), angle.tolist(), labels.tolist(), strict=True)
                if (f := tracker.update(ti, ai, Phase(li))) is not None]
    batch = extract_features(t[:-1], angle[:-1], labels[:-1], t_end=1.0, plateau_tolerance_deg=tolerance)
    assert len(streamed) == 1
    np.testing.assert_equal(astuple(streamed[0]), astuple(batch))
    assert max(len(e.records) for e in tracker._extrema) < 60


def test_streaming_tracker_memory_is_bounded_by_design() -> None:
    tracker = StrideFeatureTracker()
    tracker.update(0.0, 0.0, Phase.SWE)
    tracker.update(0.001, 0.0, Phase.STF)
    # A flapping FSM: thousands of phase changes within one "cycle".
    for k in range(2, 5000):
        tracker.update(k / 1000.0, 0.0, Phase(k % 2 + 1))
    result = tracker.update(5.0, 0.0, Phase.STF)
    assert result is not None and not result.valid
    assert "out of order" in result.reason or "missing" in result.reason
    assert len(tracker._runs) <= 5


def warped_winter_durations(stance_fraction: float) -> np.ndarray:
    """Winter's feature times (toe-off at 61 %) warped to a stance fraction, as the targets say."""
    times = np.array([0.14, 0.39, 0.71, 0.97])
    warped = np.where(times < 0.61, times * stance_fraction / 0.61,
                      stance_fraction + (times - 0.61) * (1.0 - stance_fraction) / 0.39)
    return np.diff(warped, prepend=0.0)


def test_targets_per_task() -> None:
    treadmill = load_targets("treadmill")
    level = load_targets("level_ground")
    np.testing.assert_allclose(treadmill.peak_angle_deg, [8.0, 1.0, 50.0, 1.0])
    np.testing.assert_allclose(warped_winter_durations(0.61), WINTER_D)
    for task, targets in (("treadmill", treadmill), ("level_ground", level)):
        assert targets.peak_angle_deg.shape == targets.duration_fraction.shape == (4,)
        # Durations: Winter's, re-timed to the stance fraction of the task's speed.
        stance = gait_timing(load_task(task).speed_m_s)[1]
        np.testing.assert_allclose(targets.duration_fraction, warped_winter_durations(stance),
                                   atol=6e-4)
        assert targets.peak_angle_deg[Phase.SWE] >= 0.0  # extension stop
    errors = treadmill.errors(WINTER_P, WINTER_D)
    assert errors.shape == (4, 2)
    np.testing.assert_allclose(errors[:, 0], WINTER_P - treadmill.peak_angle_deg)
    with pytest.raises(ConfigError, match="no task 'stairs'"):
        load_targets("stairs")


def test_invalid_targets_file_is_refused(tmp_path) -> None:
    path = tmp_path / "targets.yaml"
    path.write_text(
        "tasks:\n  t:\n    peak_angle_deg: [8, 1, 50, -2]\n"
        "    duration_fraction: [0.14, 0.25, 0.32, 0.26]\n"
    )
    with pytest.raises(ConfigError, match="extension stop"):
        load_targets("t", path)
    path.write_text(
        "tasks:\n  t:\n    peak_angle_deg: [8, 1, 50]\n    duration_fraction: [0.1, 0.2, 0.3, 0.2]"
    )
    with pytest.raises(ConfigError, match="tasks.t.peak_angle_deg"):
        load_targets("t", path)
