"""Plain (no rclpy) tests of the safety envelope: the sample watchdog, the rate limit, the fault models."""

from __future__ import annotations

import math

import numpy as np
import pytest
from gait_sim.faults import FaultInjector, FaultSpec, fault_from_mapping, load_faults
from knee_fsm_ic.watchdog import RECOVERED, TRIPPED, SampleWatchdog, damping_torque, rate_violation
from kneesim_core.config import ConfigError
from kneesim_core.sample import SensorSample

PERIOD = 1e-3


def feed(watchdog: SampleWatchdog, stamps, walls) -> list:
    return [(s, e) for s, w in zip(stamps, walls, strict=True) if (e := watchdog.on_sample(s, w)) is not None]


def test_watchdog_trips_on_a_wall_clock_silence_and_recovers_after_regular_samples():
    wd = SampleWatchdog(0.02, recover_samples=5, wall_clock=True)
    assert wd.poll(100.0) is None and wd.time_left(100.0) == math.inf  # not armed before a sample
    assert feed(wd, [k * PERIOD for k in range(1, 11)], [k * PERIOD for k in range(1, 11)]) == []
    assert wd.time_left(0.015) == pytest.approx(0.015)
    assert wd.poll(0.0299) is None  # 19.9 ms after the last sample
    event = wd.poll(0.0301)
    assert event.kind == TRIPPED and event.clock == "wall" and event.gap_s == pytest.approx(0.0201)
    assert event.stamp_s == pytest.approx(0.010) and wd.tripped and wd.trips == 1
    assert wd.poll(0.05) is None  # reported once
    # Samples return (the plant's stamps went on): 4 regular ones are not enough, the 5th recovers.
    stamps = [0.011 + k * PERIOD for k in range(6)]
    walls = [0.080 + k * PERIOD for k in range(6)]
    events = feed(wd, stamps, walls)
    assert [e.kind for _, e in events] == [RECOVERED]
    assert events[0][0] == pytest.approx(stamps[5])  # first sample: gap; then 5 regular ones
    assert not wd.tripped and wd.recoveries == 1 and events[0][1].gap_s == pytest.approx(0.070)


def test_watchdog_in_lockstep_ignores_a_paused_plant_but_not_lost_samples():
    wd = SampleWatchdog(0.02, recover_samples=3, wall_clock=False)
    feed(wd, [0.001, 0.002], [0.0, 0.001])
    assert wd.poll(50.0) is None and wd.time_left(50.0) == math.inf
    assert wd.on_sample(0.003, 60.0) is None  # a minute of wall time, one period of stamps: paused plant
    event = wd.on_sample(0.030, 60.001)  # 27 ms of samples lost
    assert event.kind == TRIPPED and event.clock == "stamp" and event.gap_s == pytest.approx(0.027)
    events = feed(wd, [0.031, 0.032, 0.033], [60.002, 60.003, 60.004])
    assert [e.kind for _, e in events] == [RECOVERED]


def test_a_gap_during_recovery_restarts_the_count():
    wd = SampleWatchdog(0.02, recover_samples=3, wall_clock=False)
    feed(wd, [0.001], [0.0])
    assert wd.on_sample(0.05, 0.0).kind == TRIPPED
    feed(wd, [0.051, 0.052], [0.0, 0.0])
    assert wd.on_sample(0.1, 0.0) is None and wd.tripped  # another gap: no second report
    events = feed(wd, [0.101, 0.102, 0.103], [0.0] * 3)
    assert len(events) == 1 and events[0][1].gap_s == pytest.approx(0.049)  # the longest gap of the outage
    assert wd.trips == 1 and wd.longest_gap_s == pytest.approx(0.049)


@pytest.mark.parametrize("window, recover", [(0.0, 5), (math.nan, 5), (0.02, 0)])
def test_watchdog_refuses_bad_settings(window, recover):
    with pytest.raises(ValueError):
        SampleWatchdog(window, recover)


def test_damping_torque_opposes_motion_and_is_saturated():
    assert damping_torque(1.0, 0.05, 80.0) == pytest.approx(-0.05 * math.degrees(1.0))
    assert damping_torque(-1.0, 0.05, 80.0) > 0.0
    assert damping_torque(1e6, 0.3, 80.0) == -80.0
    assert damping_torque(math.nan, 0.05, 80.0) == 0.0


def test_rate_violation_names_the_parameter_and_exempts_the_initial_set():
    current = np.tile([4.0, 10.0, 0.05], (4, 1))
    step = np.array([0.5, 5.0, 0.005])
    small = current + np.array([0.4, -4.0, 0.004])
    assert rate_violation(current, small, step) is None
    big = current.copy()
    big[2, 1] += 6.0
    assert rate_violation(current, big, step) == "SWF theta_e changes by 6, more than the 5 allowed per update"
    assert rate_violation(current, big, step, exempt=big) is None  # the safety reset's initial set


def samples(n: int, angle: float = 0.3, load: float = 600.0):
    return [SensorSample(k * PERIOD, angle + 1e-3 * k, 0.5, load, 1.0) for k in range(1, n + 1)]


def run(injector: FaultInjector, n: int = 100):
    """The delivered samples and the load-lost flags of n samples, one list entry per step."""
    return [injector.sense(s) for s in samples(n)]


def fault(kind: str, magnitude: float = 0.0, start: float = 0.0105, duration: float = 0.02,
          **extra) -> FaultSpec:
    return FaultSpec(kind=kind, start_s=start, duration_s=duration, magnitude=magnitude, **extra)


def test_without_faults_every_sample_goes_out_unchanged():
    injector = FaultInjector(dt=PERIOD)
    out = run(injector)
    assert [o for o, _ in out] == [[s] for s in samples(100)] and not any(lost for _, lost in out)
    assert injector.actuate(12.5, 0.05) == 12.5


def test_load_faults_act_only_while_active():
    truth = samples(100)
    for kind, magnitude, expected in [("load_bias", 50.0, lambda s: s.pylon_load + 50.0),
                                      ("load_drift", 1000.0, lambda s: s.pylon_load + 1000.0 * (s.t - 0.0105))]:
        out = run(FaultInjector([fault(kind, magnitude)], dt=PERIOD))
        for k, ((delivered,), _) in enumerate(out, start=1):
            s = truth[k - 1]
            want = expected(s) if 0.0105 <= s.t < 0.0305 else s.pylon_load
            assert delivered.pylon_load == pytest.approx(want), (kind, k)
    out = run(FaultInjector([fault("load_dropout")], dt=PERIOD))
    lost = [k for k, (_, flag) in enumerate(out, start=1) if flag]
    assert lost == list(range(11, 31))  # 20 samples without their load half


def test_encoder_faults():
    truth = samples(100)
    frozen = run(FaultInjector([fault("encoder_frozen")], dt=PERIOD))
    held = [o[0][0] for o in frozen[10:30]]
    assert {s.knee_angle for s in held} == {truth[10].knee_angle} and {s.knee_velocity for s in held} == {0.0}
    assert frozen[30][0][0] == truth[30]
    noisy = [o[0][0].knee_angle - s.knee_angle for o, s in zip(run(FaultInjector(
        [fault("encoder_noise", 0.01, duration=0.08)], dt=PERIOD, seed=3)), truth, strict=True)]
    burst = np.array(noisy[10:90])
    assert 0.005 < burst.std() < 0.02 and noisy[:10] == [0.0] * 10 and noisy[90:] == [0.0] * 10
    again = [o[0][0].knee_angle for o in run(FaultInjector([fault("encoder_noise", 0.01, duration=0.08)],
                                                           dt=PERIOD, seed=3))]
    assert again == [s.knee_angle + d for s, d in zip(truth, noisy, strict=True)]  # seeded
    spikes = [o[0][0].knee_angle - s.knee_angle for o, s in zip(run(FaultInjector(
        [fault("encoder_spikes", 0.5, duration=0.08, probability=0.25)], dt=PERIOD)), truth, strict=True)]
    jumps = [d for d in spikes if d != 0.0]
    assert 8 <= len(jumps) <= 35 and all(abs(abs(d) - 0.5) < 1e-12 for d in jumps)


def test_latency_delays_every_sample_and_flushes_the_backlog_at_its_end():
    out = run(FaultInjector([fault("latency", 0.005)], dt=PERIOD))
    delivered = [[s.t for s in o] for o, _ in out]
    assert delivered[10:15] == [[]] * 5  # the delay line fills: 5 samples of nothing
    assert delivered[15] == [pytest.approx(0.011)]  # then each sample 5 ms late
    assert delivered[30] == pytest.approx([0.026, 0.027, 0.028, 0.029, 0.030, 0.031])  # the latency ended
    flat = [t for ts in delivered for t in ts]
    assert flat == pytest.approx([k * PERIOD for k in range(1, 101)])  # none lost, none repeated, in order


def test_motor_faults():
    injector = FaultInjector([fault("torque_saturation", 20.0), fault("weak_motor", 0.5, start=0.05)])
    assert injector.actuate(50.0, 0.02) == 20.0 and injector.actuate(-50.0, 0.02) == -20.0
    assert injector.actuate(10.0, 0.02) == 10.0
    assert injector.actuate(50.0, 0.06) == 25.0 and injector.actuate(50.0, 0.2) == 50.0


def test_fault_files_are_validated(tmp_path):
    good = tmp_path / "faults.yaml"
    good.write_text("faults:\n  - {kind: load_bias, start_s: 2.0, duration_s: 0.5, magnitude: 80.0}\n"
                    "  - {kind: encoder_frozen, start_s: 3.0, duration_s: 0.1}\n")
    assert [f.kind for f in load_faults(good)] == ["load_bias", "encoder_frozen"]
    for text, message in [("faults:\n  - {kind: gremlins, start_s: 1.0, duration_s: 1.0}\n", "faults.0.kind"),
                          ("faults:\n  - {kind: weak_motor, start_s: 1.0, duration_s: 1.0, magnitude: 2.0}\n",
                           "outside [0, 1]"),
                          ("faults:\n  - {kind: latency, start_s: -1.0, duration_s: 1.0}\n",
                           "faults.0.start_s"),
                          ("faults: [{kind: latency, start_s: 1.0, duration_s: .nan}]\n", "duration_s"),
                          ("faults: [oops\n", "not valid YAML")]:
        bad = tmp_path / "bad.yaml"
        bad.write_text(text)
        with pytest.raises(ConfigError, match=message.replace("[", r"\[")):
            load_faults(bad)
    with pytest.raises(ConfigError, match="request: duration_s: Input should be greater than 0"):
        fault_from_mapping({"kind": "load_bias", "start_s": 0.0, "duration_s": 0.0}, "request")
