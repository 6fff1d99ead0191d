"""The FSM impedance controller: order, bounds, bad samples, saturation, timeout, config."""

from __future__ import annotations

import math
import timeit

import numpy as np
import pytest
import yaml
from knee_fsm_ic.controller import FsmImpedanceController, phase_from_sensors
from knee_fsm_ic.evidence import MassAssignment
from knee_fsm_ic.impedance import ImpedanceSet, Phase, PhaseImpedance, impedance_torque
from knee_fsm_ic.reference import PEAK_HYSTERESIS_DEG, GroundTruthPhaseController, synthetic_gait
from knee_fsm_ic.settings import DEFAULT_CONFIG_PATH, load_controller_config
from kneesim_core.config import ConfigError
from kneesim_core.sample import GroundTruth, SensorSample

BODY_WEIGHT_N = 700.0


def make(detector: str = "ds", **updates) -> FsmImpedanceController:
    config = load_controller_config().model_copy(update={"detector": detector, **updates})
    return FsmImpedanceController(config, body_weight_n=BODY_WEIGHT_N)


@pytest.mark.parametrize("detector", ["threshold", "ds"])
def test_phase_order_is_never_violated(detector: str) -> None:
    # Noisy data makes the threshold detector fire hundreds of spurious transitions:
    # the order must hold regardless.
    gait = synthetic_gait(60, seed=5, angle_noise_deg=1.0, load_noise_bw=0.05, spike_fraction=0.01)
    controller = make(detector)
    previous = controller.phase
    for sample in gait.samples():
        controller.step(sample)
        phase = controller.phase
        if phase is not previous:
            assert phase is previous.next(), f"{previous} -> {phase}"
        previous = phase
    events = controller.drain_events()
    assert events and all(e.to_phase is e.from_phase.next() for e in events)
    assert controller.drain_events() == []  # drained
    assert controller.strides == sum(e.to_phase is Phase.STF for e in events)
    assert [e.stride for e in events if e.to_phase is Phase.STF] == list(range(1, controller.strides + 1))
    for event in events:
        assert all(isinstance(m, MassAssignment) for _, m in event.sources)


def test_out_of_bounds_update_is_refused_and_the_last_valid_set_kept() -> None:
    controller = make()
    initial = controller.impedance
    ok, reason = controller.set_phase_impedance(Phase.STF, PhaseImpedance(12.0, 5.0, 0.05))
    assert not ok and "STF" in reason and "stiffness" in reason
    assert controller.impedance == initial
    bad = initial.replace(Phase.SWE, PhaseImpedance(0.3, 5.0, 0.5))
    ok, reason = controller.set_impedance(bad)
    assert not ok and "SWE" in reason and "damping" in reason
    ok, reason = controller.set_phase_impedance(Phase.SWF, PhaseImpedance(0.2, math.nan, 0.004))
    assert not ok and "equilibrium" in reason
    assert controller.impedance == initial

    good = PhaseImpedance(4.0, 8.0, 0.04)
    assert controller.set_phase_impedance(Phase.STF, good) == (True, None)
    assert controller.impedance[Phase.STF] == good
    # A refused full set leaves the accepted per-phase update in force.
    assert not controller.set_impedance(bad)[0]
    assert controller.impedance[Phase.STF] == good
    # The new set is what the law uses: STF torque at 0 deg, at rest.
    tau = controller.step(SensorSample(0.0, 0.0, 0.0, BODY_WEIGHT_N, 0.0))
    assert tau == pytest.approx(4.0 * 8.0)


def test_non_finite_samples_are_rejected_counted_and_torque_stays_finite() -> None:
    controller = make(hold_rejected_samples=5)
    stf = controller.impedance[Phase.STF]
    tau = controller.step(SensorSample(0.0, math.radians(10.0), 0.0, BODY_WEIGHT_N, 0.0))
    assert tau == pytest.approx(stf.stiffness * (stf.equilibrium - 10.0))  # the law at 10 deg, at rest
    assert abs(tau) < controller.torque_limit_nm
    bad = [
        SensorSample(0.001, math.nan, 0.0, BODY_WEIGHT_N, 0.0),
        SensorSample(0.002, 0.1, math.inf, BODY_WEIGHT_N, 0.0),
        SensorSample(0.003, 0.1, 0.0, -math.inf, 0.0),
        SensorSample(math.nan, 0.1, 0.0, BODY_WEIGHT_N, 0.0),
        SensorSample(0.0, 0.1, 0.0, BODY_WEIGHT_N, 0.0),  # time not after the last sample
    ]
    for sample in bad:
        assert controller.step(sample) == tau  # held
    assert controller.rejected_samples == 5
    assert controller.phase is Phase.STF and controller.time_in_phase == 0.0
    # Beyond the hold the knee goes passive, once reported as a sensor fault.
    assert controller.step(bad[0]) == 0.0
    assert controller.step(bad[0]) == 0.0
    faults = controller.drain_faults()
    assert [f.kind for f in faults] == ["sensor"]
    assert controller.sensor_faults == 1
    # A valid sample restores normal control.
    tau = controller.step(SensorSample(0.01, math.radians(20.0), 0.0, BODY_WEIGHT_N, 0.0))
    assert math.isfinite(tau) and tau != 0.0
    assert controller.rejected_samples == 7


def test_torque_never_exceeds_the_limit() -> None:
    rng = np.random.default_rng(3)
    for limit in (80.0, 30.0):
        controller = make(torque_limit_nm=limit)
        stiff = ImpedanceSet.from_array(np.tile([10.0, 120.0, 0.3], (4, 1)))
        assert controller.set_impedance(stiff)[0]
        for k in range(5000):
            sample = SensorSample(
                k / 1000.0,
                rng.uniform(-0.5, 2.5),
                rng.uniform(-30.0, 30.0),
                rng.uniform(-100.0, 1500.0),
                0.0,
            )
            assert abs(controller.step(sample)) <= limit


@pytest.mark.parametrize("detector", ["threshold", "ds"])
def test_timeout_enters_safe_mode_and_gait_resumes(detector: str) -> None:
    controller = make(detector)
    config = controller.config
    before = synthetic_gait(5, seed=6)
    for sample in before.samples():
        controller.step(sample)
    assert controller.strides == 4 and controller.phase is Phase.SWE
    swe_entry = controller.drain_events()[-1].t
    # 10 s without load: the foot hangs, the knee rests at 5 deg.
    t_end = float(before.heel_strikes[-1])
    gap = 10.0
    for k in range(int(gap * 1000)):
        controller.step(SensorSample(t_end + k / 1000.0, math.radians(5.0), 0.0, 0.0, 0.0))
        if controller.safe_mode:
            # The documented safe behaviour: the stance-like safe impedance.
            expected = config.safe_impedance.stiffness_nm_per_deg * (
                config.safe_impedance.equilibrium_deg - 5.0
            )
            assert controller.torque == pytest.approx(expected)
    assert controller.safe_mode and controller.phase is None
    faults = controller.drain_faults()
    assert [f.kind for f in faults] == ["timeout"]
    assert faults[0].phase is Phase.SWE
    assert faults[0].t == pytest.approx(swe_entry + config.timeout_s, abs=0.002)
    assert controller.timeouts == 1
    assert controller.drain_events() == []  # safe mode is no gait event

    after = synthetic_gait(10, seed=7)
    offset = t_end + gap
    for sample in after.samples():
        controller.step(
            SensorSample(sample.t + offset, sample.knee_angle, sample.knee_velocity, sample.pylon_load, 0.0)
        )
    events = controller.drain_events()
    restart = events[0]
    assert restart.from_phase is None and restart.to_phase is Phase.STF
    assert restart.t == pytest.approx(offset, abs=0.02)  # the first heel strike
    assert all(e.to_phase is e.from_phase.next() for e in events[1:])
    # Normal cycling: the 9 heel strikes after the restart, and no further fault.
    assert controller.strides == 4 + 9
    assert controller.drain_faults() == []


def _write(tmp_path, edit) -> str:
    data = yaml.safe_load(DEFAULT_CONFIG_PATH.read_text())
    edit(data)
    path = tmp_path / "controller.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda d: d.update(dwell_s="long"), "dwell_s"),
        (lambda d: d.update(detector="neural"), "detector"),
        (lambda d: d["dempster_shafer"].update(belief_threshold=1.5), "dempster_shafer.belief_threshold"),
        (lambda d: d["threshold"].update(loading_fraction_bw=-1), "threshold.loading_fraction_bw"),
        (
            lambda d: d["dempster_shafer"]["swe_to_stf"]["loaded_fraction"].update(max_belief=2),
            "dempster_shafer.swe_to_stf.loaded_fraction.max_belief",
        ),
        (lambda d: d.update(torque_limt_nm=80), "torque_limt_nm"),  # unknown key (typo)
        (lambda d: d["impedance"]["stf"].update(colour="red"), "impedance.stf.colour"),
        (lambda d: d.pop("timeout_s"), "timeout_s"),
        (lambda d: d["impedance"]["stf"].update(stiffness_nm_per_deg=12.0), "stiffness"),
        (
            lambda d: d["dempster_shafer"]["ste_to_swf"]["unloaded_fraction"].update(threshold=math.nan),
            "dempster_shafer.ste_to_swf.unloaded_fraction.threshold",
        ),
        (lambda d: d["threshold"].update(stopped_velocity_deg_s=math.inf), "threshold.stopped_velocity_deg_s"),
    ],
)
def test_invalid_yaml_is_refused_naming_the_field(tmp_path, edit, field: str) -> None:
    path = _write(tmp_path, edit)
    with pytest.raises(ConfigError) as error:
        load_controller_config(path)
    assert field in str(error.value)
    assert path in str(error.value)


def test_malformed_yaml_is_refused_with_its_line(tmp_path) -> None:
    path = tmp_path / "controller.yaml"
    path.write_text(DEFAULT_CONFIG_PATH.read_text().replace("dwell_s: 0.05", "dwell_s: [0.05"))
    with pytest.raises(ConfigError, match=r"not valid YAML \(line \d+") as error:
        load_controller_config(path)
    assert str(path) in str(error.value)


def test_packaged_config_loads() -> None:
    config = load_controller_config()
    assert config.detector in ("ds", "threshold")
    assert config.torque_limit_nm == 80.0
    assert config.impedance.to_set().violation(config.impedance_bounds.to_bounds()) is None


def past_the_peak(gait, starts: np.ndarray, peaks: np.ndarray) -> np.ndarray:
    """First sample after each peak with the true angle PEAK_HYSTERESIS_DEG below the phase's maximum."""
    times = []
    for start, peak in zip(starts, peaks, strict=True):
        after = gait.t >= peak
        in_phase = (gait.t >= start) & (gait.t <= peak + 0.2)
        top = gait.true_knee_angle[in_phase].max()
        below = after & (gait.true_knee_angle < top - math.radians(PEAK_HYSTERESIS_DEG))
        times.append(gait.t[np.argmax(below)])
    return np.array(times)


def test_ground_truth_reference_switches_phase_at_the_true_events() -> None:
    gait = synthetic_gait(6, seed=8)
    true_velocity = np.gradient(gait.true_knee_angle, gait.t)
    index = np.searchsorted(gait.heel_strikes, gait.t, side="right") - 1
    stance = gait.t < gait.toe_offs[index]
    truths: list[GroundTruth] = []  # the truth of the sample being stepped is the last one
    reference = GroundTruthPhaseController.from_config(load_controller_config(), truth=lambda: truths[-1])
    changes = []
    for k, sample in enumerate(gait.samples()):
        truths.append(GroundTruth(
            sample.t,
            bool(stance[k]),
            bool(stance[k] and (k == 0 or not stance[k - 1])),
            bool(not stance[k] and stance[k - 1]),
            float(gait.true_knee_angle[k]),
            float(true_velocity[k]),
            0.0,
            0.0,
            0.9,
            False,
        ))
        previous = reference.phase
        tau = reference.step(sample)
        if reference.phase is not previous:
            changes.append((sample.t, reference.phase))
        law = impedance_torque(reference.impedance[reference.phase], sample.knee_angle, sample.knee_velocity)
        assert tau == law
    true_events = {
        Phase.STF: gait.heel_strikes[:-1],
        Phase.STE: past_the_peak(gait, gait.heel_strikes[:-1], gait.stance_peaks),
        Phase.SWF: gait.toe_offs,
        Phase.SWE: past_the_peak(gait, gait.toe_offs, gait.swing_peaks),
    }
    for phase, times in true_events.items():
        entered = np.array([t for t, p in changes if p is phase])
        np.testing.assert_allclose(entered, times, atol=0.002)
    # Shared impedance handling: the same refusal as the FSM controller.
    ok, reason = reference.set_phase_impedance(Phase.STE, PhaseImpedance(-1.0, 5.0, 0.03))
    assert not ok and "stiffness" in reason


def reference_phases(knee_deg: np.ndarray, grf_n: np.ndarray, sound_grf_n: np.ndarray) -> list[Phase]:
    """The reference's phase per 1-ms sample of a stance with these true signals."""
    truths: list[GroundTruth] = []
    reference = GroundTruthPhaseController.from_config(load_controller_config(), truth=lambda: truths[-1])
    knee = np.radians(knee_deg)
    velocity = np.gradient(knee, 0.001)
    phases = []
    for k in range(len(knee)):
        t = 0.001 * k
        sample = SensorSample(t, float(knee[k]), float(velocity[k]), float(grf_n[k]), 0.0)
        truths.append(GroundTruth(t, True, k == 0, False, float(knee[k]), float(velocity[k]),
                                  float(grf_n[k]), float(sound_grf_n[k]), 0.9, False))
        reference.step(sample)
        phases.append(reference.phase)
    return phases


def test_reference_stance_peak_is_not_the_heel_strike_impact() -> None:
    """A knee that lands on its extension stop is flexed a degree by the impact and springs
    back within 20 ms (the plant's contact spheres do this); STF must last to the real peak."""
    t = np.arange(0.0, 0.4, 0.001)
    impact = 1.0 * np.exp(-(((t - 0.008) / 0.004) ** 2))  # up by 1 deg, back by 20 ms
    flexion = 10.0 * np.sin(np.pi * np.clip((t - 0.03) / 0.3, 0.0, 1.0))  # peak at 180 ms
    grf, sound = np.full_like(t, 600.0), np.where(t < 0.1, 300.0, 0.0)
    phases = reference_phases(impact + flexion, grf, sound)
    first_ste = phases.index(Phase.STE)
    assert 0.200 < t[first_ste] < 0.220, t[first_ste]  # 0.5 deg below the peak: 30 ms after it
    assert set(phases[:first_ste]) == {Phase.STF}


def test_reference_unloading_needs_single_support_first() -> None:
    """STE -> SWF on unloading only after the prosthesis has carried the body alone: the heel
    strike's impact, which briefly loads the new foot more than the trailing one, does not
    count, so weight acceptance that hands back to the sound foot stays in stance."""
    t = np.arange(0.0, 0.4, 0.001)
    knee = 10.0 * np.sin(np.pi * np.clip(t / 0.06, 0.0, 1.0))  # stance peak at 30 ms, then STE
    impact = (t < 0.03).astype(float)
    grf = np.where(impact > 0, 600.0, 250.0)  # the impact, then less than the sound foot
    sound = np.where(impact > 0, 300.0, 400.0)
    phases = reference_phases(knee, grf, sound)
    assert Phase.STE in phases and Phase.SWF not in phases
    # With single support first, the same hand-over is the unloading that starts swing.
    sound_single = np.where((t > 0.1) & (t < 0.2), 0.0, sound)
    phases = reference_phases(knee, grf, sound_single)
    assert phases[-1] is Phase.SWF and phases[int(0.2 / 0.001)] is Phase.SWF


def per_sample_cost(detector: str, samples: list[SensorSample]) -> float:
    step = make(detector).step
    return timeit.timeit(lambda: [step(s) for s in samples], number=1) / len(samples)


@pytest.mark.parametrize("detector", ["threshold", "ds"])
def test_per_sample_cost(detector: str) -> None:
    samples = list(synthetic_gait(20, seed=9).samples())
    best = min(per_sample_cost(detector, samples) for _ in range(3))
    print(f"\n{detector}: {1e6 * best:.1f} us per sample (best of 3 runs of {len(samples)} samples)")


def test_the_factory_builds_every_controller_with_one_step_signature() -> None:
    """Issue 21, point 4: one factory, one ``step(sample)``; the reference reads its truth per sample."""
    from knee_fsm_ic.factory import CONTROLLERS, make_controller

    sample = SensorSample(0.0, 0.1, 0.0, 700.0, 0.0)
    truth = GroundTruth(0.0, True, True, False, 0.1, 0.0, 700.0, 0.0, 0.9, False)
    asked = []
    for kind in CONTROLLERS:
        controller = make_controller(kind, body_weight_n=BODY_WEIGHT_N, truth=lambda: asked.append(1) or truth)
        assert math.isfinite(controller.step(sample)) and controller.phase is Phase.STF, kind
    assert asked == [1]  # the reference, once for its one sample
    with pytest.raises(ValueError, match="needs the ground truth"):
        make_controller("reference", body_weight_n=BODY_WEIGHT_N)
    with pytest.raises(ValueError, match="controller must be one of ds, threshold, reference"):
        make_controller("fsm", body_weight_n=BODY_WEIGHT_N)
    too_stiff = load_controller_config().impedance.to_set().as_array()
    too_stiff[0, 0] = 1e3
    with pytest.raises(ValueError, match="impedance refused: STF"):
        make_controller("ds", body_weight_n=BODY_WEIGHT_N, impedance=ImpedanceSet.from_array(too_stiff))


@pytest.mark.parametrize(("angle_deg", "velocity", "load_bw", "phase"), [
    (55.0, 0.3, 0.0, Phase.SWF),   # the plant's fresh trial: unloaded at the swing peak
    (55.0, -0.2, 0.0, Phase.SWF),  # a first velocity of noise does not make it SWE
    (40.0, -5.0, 0.0, Phase.SWE),  # extending in swing
    (20.0, 5.0, 0.0, Phase.SWF),   # flexing in swing
    (2.0, 0.1, 0.0, Phase.STF),    # extended at rest on a load reading not yet risen
    (5.0, 0.5, 1.0, Phase.STF),    # standing / stance flexion
    (10.0, -2.0, 1.0, Phase.STE),  # stance extension
])
def test_the_first_sample_sets_the_starting_phase(angle_deg, velocity, load_bw, phase) -> None:
    sample = SensorSample(0.001, math.radians(angle_deg), velocity, load_bw * BODY_WEIGHT_N, 0.0)
    assert phase_from_sensors(sample, BODY_WEIGHT_N) is phase
    controller = make()
    torque = controller.step(sample)
    assert controller.phase is phase
    assert torque == impedance_torque(controller.impedance[phase], sample.knee_angle, sample.knee_velocity)


def test_a_fresh_controller_at_the_swing_peak_applies_the_swing_impedance_not_stf() -> None:
    """Issue 24: STF's 3.6 Nm/deg towards 0 deg at 55 deg is -198 Nm, saturated at -80 Nm."""
    controller = make()
    torque = controller.step(SensorSample(0.001, math.radians(55.0), 0.0, 0.0, 0.0))
    swf = controller.impedance[Phase.SWF]
    assert torque == pytest.approx(impedance_torque(swf, math.radians(55.0), 0.0))
    assert abs(torque) < 0.5 * controller.torque_limit_nm


def test_join_names_the_starting_phase_over_the_first_sample() -> None:
    controller = make()
    controller.join(Phase.SWE)
    controller.step(SensorSample(0.001, math.radians(55.0), 0.0, 0.0, 0.0))
    assert controller.phase is Phase.SWE
