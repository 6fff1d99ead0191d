"""Evidence algebra and the two transition detectors on synthetic gait."""

from __future__ import annotations

import math

import numpy as np
import pytest
from knee_fsm_ic.controller import FsmImpedanceController
from knee_fsm_ic.detectors import (
    DempsterShaferDetector,
    PhaseContext,
    ThresholdDetector,
    VelocityEstimator,
)
from knee_fsm_ic.evidence import MassAssignment, combine, ramp_mass
from knee_fsm_ic.impedance import Phase
from knee_fsm_ic.reference import SyntheticGait, stance_load_profile, synthetic_gait
from knee_fsm_ic.settings import load_controller_config
from kneesim.sim.walk import match_events
from kneesim_core.sample import SensorSample

BODY_WEIGHT_N = 700.0
MATCH_TOLERANCE_S = 0.06  # 5 % of a 1.2 s stride
NOISE = {"angle_noise_deg": 1.0, "load_noise_bw": 0.05, "spike_fraction": 0.005}


# --- evidence algebra -------------------------------------------------------------------


def test_dempster_combination_by_hand() -> None:
    a = MassAssignment(0.6, 0.1, 0.3)
    b = MassAssignment(0.2, 0.5, 0.3)
    # Conjunctive masses: T = .6*.2 + .6*.3 + .3*.2 = .36, N = .1*.5 + .1*.3 + .3*.5 = .23,
    # Theta = .3*.3 = .09, empty set K = .6*.5 + .1*.2 = .32 (and .36+.23+.09+.32 = 1).
    result = combine([a, b])
    assert result.conflict == pytest.approx(0.32)
    assert not result.total_conflict
    assert result.mass.transition == pytest.approx(0.36 / 0.68)
    assert result.mass.no_transition == pytest.approx(0.23 / 0.68)
    assert result.mass.ignorance == pytest.approx(0.09 / 0.68)
    assert result.belief == pytest.approx(0.36 / 0.68)
    assert result.plausibility == pytest.approx(0.45 / 0.68)


def test_combination_is_associative_and_reports_the_total_conflict() -> None:
    a, b, c = (
        MassAssignment(0.6, 0.1, 0.3),
        MassAssignment(0.2, 0.5, 0.3),
        MassAssignment(0.7, 0, 0.3),
    )
    ab = combine([a, b])
    pairwise = combine([ab.mass, c])
    at_once = combine([c, a, b])
    for field in ("transition", "no_transition", "ignorance"):
        assert getattr(at_once.mass, field) == pytest.approx(getattr(pairwise.mass, field))
    # Conflict of the whole: 1 - (1 - K_ab)(1 - K_abc) when combining pairwise.
    expected = 1.0 - (1.0 - ab.conflict) * (1.0 - pairwise.conflict)
    assert at_once.conflict == pytest.approx(expected)


def test_total_conflict_gives_ignorance_and_is_flagged() -> None:
    result = combine([MassAssignment(1.0, 0.0, 0.0), MassAssignment(0.0, 1.0, 0.0)])
    assert result.total_conflict
    assert result.conflict == 1.0
    assert result.mass == MassAssignment.vacuous()


def test_vacuous_source_is_neutral_and_no_source_is_ignorance() -> None:
    m = MassAssignment(0.5, 0.2, 0.3)
    result = combine([m, MassAssignment.vacuous()])
    assert result.mass.transition == pytest.approx(0.5)
    assert result.conflict == 0.0
    assert combine([]).mass == MassAssignment.vacuous()


@pytest.mark.parametrize("masses", [(-0.1, 0.6, 0.5), (0.5, 0.6, 0.0), (math.nan, 0.5, 0.5)])
def test_mass_assignment_is_validated(masses: tuple[float, float, float]) -> None:
    with pytest.raises(ValueError, match="masses"):
        MassAssignment(*masses)


def test_ramp_mass_shape() -> None:
    at = ramp_mass(5.0, 5.0, 2.0, 0.8, 0.6)
    assert (at.transition, at.no_transition) == pytest.approx((0.4, 0.3))
    assert at.ignorance == pytest.approx(0.3)
    far_above = ramp_mass(10.0, 5.0, 2.0, 0.8, 0.6)
    assert (far_above.transition, far_above.no_transition, far_above.ignorance) == pytest.approx(
        (0.8, 0.0, 0.2)
    )
    far_below = ramp_mass(0.0, 5.0, 2.0, 0.8)  # symmetric by default
    assert (far_below.transition, far_below.no_transition) == pytest.approx((0.0, 0.8))
    mirrored = ramp_mass(0.0, 5.0, 2.0, 0.8, 0.6, below=True)
    assert mirrored.transition == pytest.approx(0.8)
    quarter = ramp_mass(5.5, 5.0, 2.0, 1.0, 1.0)  # s = 0.75
    assert (quarter.transition, quarter.no_transition) == pytest.approx((0.75, 0.25))
    with pytest.raises(ValueError, match="width"):
        ramp_mass(1.0, 0.0, 0.0, 0.5)
    with pytest.raises(ValueError, match="max_belief"):
        ramp_mass(1.0, 0.0, 1.0, 1.5)


# --- signal conditioning ----------------------------------------------------------------


def test_velocity_estimator_tracks_slopes_with_irregular_steps() -> None:
    estimator = VelocityEstimator(25.0)
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.0005, 0.0015, 2000))
    for ti in t:
        v = estimator.update(float(ti), 3.0 * float(ti) + 1.0)
    assert v == pytest.approx(3.0, rel=1e-6)
    assert estimator.update(float(t[-1]), 100.0) == v  # no time step: no change
    # A 1 Hz sine is far below the cutoff: amplitude within 1 %, small lag.
    estimator.reset()
    t = np.arange(0.0, 3.0, 0.001)
    v = np.array([estimator.update(ti, math.sin(2 * math.pi * ti)) for ti in t.tolist()])
    assert np.abs(v[1000:]).max() == pytest.approx(2 * math.pi, rel=0.01)


# --- detectors on synthetic gait --------------------------------------------------------


def match(truth: np.ndarray, detected: list[float]) -> tuple[np.ndarray, int, int]:
    """Lags (detected - true) [s], missed and extra events, as ``kneesim walk`` reports them."""
    paired = match_events(truth, detected, MATCH_TOLERANCE_S)
    return paired.errors_s, paired.missed, paired.extra


def run_controller(gait: SyntheticGait, detector: str, body_weight_n: float = BODY_WEIGHT_N):
    config = load_controller_config().model_copy(update={"detector": detector})
    controller = FsmImpedanceController(config, body_weight_n=body_weight_n)
    for sample in gait.samples():
        controller.step(sample)
    return controller, controller.drain_events()


def score(gait: SyntheticGait, events) -> dict[Phase, tuple[np.ndarray, int, int]]:
    """Per transition (keyed by the phase it ends): lags, missed, extra."""
    truth = {
        Phase.STF: gait.stance_peaks,
        Phase.STE: gait.toe_offs,
        Phase.SWF: gait.swing_peaks,
        # The controller starts in STF at the first heel strike; the stream ends just
        # before the last one.
        Phase.SWE: gait.heel_strikes[1:-1],
    }
    return {
        phase: match(true_times, [e.t for e in events if e.from_phase is phase])
        for phase, true_times in truth.items()
    }


@pytest.fixture(scope="module")
def clean_gait() -> SyntheticGait:
    return synthetic_gait(200, seed=1)


@pytest.fixture(scope="module")
def noisy_gait() -> SyntheticGait:
    return synthetic_gait(200, seed=2, **NOISE)


@pytest.mark.parametrize("detector", ["threshold", "ds"])
def test_clean_gait_every_event_detected_in_order(clean_gait: SyntheticGait, detector: str) -> None:
    controller, events = run_controller(clean_gait, detector)
    assert all(e.to_phase is e.from_phase.next() for e in events)
    results = score(clean_gait, events)
    for phase, (_, missed, extra) in results.items():
        assert (missed, extra) == (0, 0), phase.name
    assert controller.strides == clean_gait.heel_strikes.size - 2
    assert controller.timeouts == 0
    heel_strike_lag = np.median(np.abs(results[Phase.SWE][0]))
    toe_off_lag = np.median(np.abs(results[Phase.STE][0]))
    print(
        f"\n{detector}: median |lag| heel strike {1e3 * heel_strike_lag:.1f} ms, "
        f"toe-off {1e3 * toe_off_lag:.1f} ms, stance peak "
        f"{1e3 * np.median(results[Phase.STF][0]):+.1f} ms, swing peak "
        f"{1e3 * np.median(results[Phase.SWF][0]):+.1f} ms"
    )
    assert heel_strike_lag < 0.020
    assert toe_off_lag < 0.020


def test_noisy_gait_ds_is_more_robust_than_thresholds(noisy_gait: SyntheticGait) -> None:
    """Load noise 5 % BW, angle noise 1 deg, 0.5 % spikes (15 deg, 0.5 BW), 200 strides."""
    errors = {}
    for detector in ("threshold", "ds"):
        _, events = run_controller(noisy_gait, detector)
        results = score(noisy_gait, events)
        errors[detector] = sum(missed + extra for _, missed, extra in results.values())
        detail = ", ".join(
            f"{phase.name}->{phase.next().name} missed {missed} extra {extra}"
            for phase, (_, missed, extra) in results.items()
        )
        print(f"\n{detector}: {errors[detector]} wrong/missed/extra transitions ({detail})")
    transitions = 4 * 200
    assert errors["ds"] <= 0.01 * transitions
    assert errors["ds"] < errors["threshold"] / 10


@pytest.mark.parametrize("body_weight_n", [450.0, 1000.0])
def test_one_ds_parameter_set_serves_other_subjects(body_weight_n: float) -> None:
    """The subject weighs 450 or 1000 N; the controller is told 700 N."""
    gait = synthetic_gait(40, seed=4, body_weight_n=body_weight_n, **NOISE)
    controller, events = run_controller(gait, "ds", body_weight_n=BODY_WEIGHT_N)
    for phase, (_, missed, extra) in score(gait, events).items():
        assert (missed, extra) == (0, 0), phase.name
    # The stance-load estimate (a mean over each detected stance) has moved from the 700 N it
    # was told to this subject's mean stance load, whatever the noise.
    mean_stance_load = body_weight_n * stance_load_profile(np.linspace(0.0, 1.0, 1001)).mean()
    assert controller.detector.stance_load_n == pytest.approx(mean_stance_load, rel=0.05)


# --- detector units ---------------------------------------------------------------------


def context() -> PhaseContext:
    return PhaseContext.from_timing(BODY_WEIGHT_N, load_controller_config().timing)


def sample(t: float, angle_deg: float, velocity_deg_s: float, load_bw: float) -> SensorSample:
    return SensorSample(
        t, math.radians(angle_deg), math.radians(velocity_deg_s), load_bw * BODY_WEIGHT_N, 0.0
    )


def test_threshold_rules_are_a_logical_and_after_the_dwell() -> None:
    config = load_controller_config()
    detector = ThresholdDetector(config.threshold, config.dwell_s)
    ctx = context()
    flexed_stopped = sample(1.0, 12.0, -1.0, 1.0)
    assert detector.check(Phase.STF, flexed_stopped, 0.2, ctx).fires
    assert not detector.check(Phase.STF, flexed_stopped, 0.01, ctx).fires  # dwell
    decision = detector.check(Phase.STF, sample(1.0, 12.0, 30.0, 1.0), 0.2, ctx)
    assert not decision.fires  # flexed, but still flexing
    assert dict(decision.sources())["flexion"].transition == 1.0
    assert dict(decision.sources())["velocity"].no_transition == 1.0
    assert not detector.check(Phase.STF, sample(1.0, 3.0, -1.0, 1.0), 0.2, ctx).fires
    assert detector.check(Phase.STE, sample(1.0, 30.0, 100.0, 0.05), 0.2, ctx).fires
    assert not detector.check(Phase.STE, sample(1.0, 30.0, 100.0, 0.5), 0.2, ctx).fires
    assert detector.check(Phase.SWE, sample(1.0, 2.0, 0.0, 0.3), 0.2, ctx).fires
    assert not detector.check(Phase.SWE, sample(1.0, 2.0, 0.0, 0.1), 0.2, ctx).fires


def test_ds_single_spike_cannot_fire_a_heel_strike() -> None:
    """Early swing extension: a 1 BW load spike on one sample is removed by the median."""
    config = load_controller_config()
    detector = DempsterShaferDetector(config.dempster_shafer, config.dwell_s)
    ctx = context()
    t0 = 10.0
    for k in range(300):
        t = t0 + k / 1000.0
        load = 1.0 if k == 150 else 0.0
        decision = detector.check(Phase.SWE, sample(t, 2.0, -50.0, load), t - t0, ctx)
        assert not decision.fires
    # Sustained loading fires, after the confirmation time, with the evidence on record.
    fired = None
    for k in range(300, 400):
        t = t0 + k / 1000.0
        decision = detector.check(Phase.SWE, sample(t, 2.0, 0.0, 1.0), t - t0, ctx)
        if decision.fires:
            fired = k
            break
    assert fired is not None and fired - 300 <= 6
    sources = dict(decision.sources())
    assert set(sources) == {"load", "extension", "time"}
    assert sources["load"].transition == pytest.approx(0.9)
    assert decision.belief >= config.dempster_shafer.belief_threshold
