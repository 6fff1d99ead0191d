"""Impedance-update loop and policy bank on synthetic strides (no plant).

Strides are built with known features, so every number the loop produces (window
averages, scaled states, costs, increments, resets, success) can be checked
against a hand computation.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest
from knee_fsm_ic.features import StrideFeatures, Targets
from knee_fsm_ic.impedance import ImpedanceSet
from knee_fsm_ic.settings import load_controller_config
from kneesim_core.config import ConfigError
from pice_tuner.config import load_tuner_config
from pice_tuner.policy_bank import PolicyBank
from pice_tuner.samples import SampleSet
from pice_tuner.update_loop import ImpedanceUpdateLoop, serve_update

# The calibrated preset: its action steps, exploration and re-activation rules are what
# these hand computations were written against.
CONFIG = load_tuner_config(preset="calibrated")
TARGETS = Targets("synthetic", np.array([8.0, 1.0, 50.0, 1.0]), np.array([0.14, 0.25, 0.32, 0.26]))
BOUNDS = load_controller_config().impedance_bounds.to_bounds()
INITIAL = np.array([[4.5, 5.0, 0.05], [1.0, 10.0, 0.03], [0.15, 50.0, 0.004], [0.3, 5.0, 0.012]])
ZERO = np.zeros((4, 3))


def stride(peak_error=(0.0, 0.0, 0.0, 0.0), duration_error=(0.0, 0.0, 0.0, 0.0), t=0.0,
           valid=True, reason="missing phase(s): STE") -> StrideFeatures:
    """A 1.2 s stride whose features are the targets plus the given errors."""
    P = TARGETS.peak_angle_deg + np.asarray(peak_error, float)
    D = TARGETS.duration_fraction + np.asarray(duration_error, float)
    if not valid:
        P = np.full(4, math.nan)
    return StrideFeatures(t, 1.2, tuple(P), tuple(t + 1.2 * np.cumsum(D)), tuple(D), valid,
                          None if valid else reason)


def make_loop(config=CONFIG) -> ImpedanceUpdateLoop:
    return ImpedanceUpdateLoop(config, TARGETS, ImpedanceSet.from_array(INITIAL), BOUNDS)


def feed(loop, strides):
    """Feed strides; return the requests in order."""
    return [r for r in map(loop.on_stride, strides) if r is not None]


def window(loop, n=None, **kwargs):
    """Feed settle + window strides of the same features; return the one request."""
    n = n or CONFIG.loop.settle_strides + CONFIG.loop.window_strides
    requests = feed(loop, [stride(**kwargs) for _ in range(n)])
    assert len(requests) == 1
    return requests[0]


def test_window_of_four_after_one_settle_stride_averages_features():
    loop = make_loop()
    errors = [(1.0, 0, 0, 0), (2.0, 0, 0, 0), (3.0, 0, 0, 0), (4.0, 0, 0, 0)]
    # The first stride (settle) has a wild error that must not enter the average.
    strides = [stride((7.9, 0, 0, 0))] + [stride(e, (0.01, 0, 0, 0)) for e in errors]
    assert [loop.on_stride(s) for s in strides[:4]] == [None] * 4
    request = loop.on_stride(strides[4])
    assert request is not None and request.index == 0 and request.n_valid == 4
    np.testing.assert_allclose(request.P[0], 8.0 + 2.5)
    np.testing.assert_allclose(request.x[0], [2.5 / 8.0, 0.01 / 0.24])
    assert loop.counters.settle_skipped == 1
    assert request.samples == ()  # nothing to complete at the first update
    result = loop.complete(request, ZERO)
    # After the update one stride runs partly under the old impedance: skipped again.
    assert feed(loop, [stride() for _ in range(4)]) == []
    assert loop.counters.settle_skipped == 2
    assert loop.on_stride(stride()) is not None
    assert result.finished is False


def test_invalid_strides_are_excluded_and_counted_and_nan_never_reaches_a_sample():
    loop = make_loop()
    first = window(loop, peak_error=(1.0, 0, 0, 0))
    loop.complete(first, np.full((4, 3), 0.5))
    mixed = [stride()] + [stride((2.0, 0, 0, 0)), stride(valid=False), stride((4.0, 0, 0, 0)),
                          stride(valid=False)]
    request = feed(loop, mixed)[0]
    assert request.n_valid == 2
    np.testing.assert_allclose(request.P[0], 11.0)
    assert loop.counters.invalid == 2
    assert loop.counters.invalid_reasons["missing phase(s): STE"] == 2
    for _, sample in request.samples:
        assert np.isfinite(sample.x).all() and np.isfinite(sample.x_next).all()
        assert np.isfinite(sample.u).all() and math.isfinite(sample.g)
    loop.complete(request, ZERO)
    # A window with fewer than min_valid_strides valid strides is discarded, no request (when
    # no phase is missing from most of them: that is a safety event, tested below).
    too_long = "cycle duration 3.100 s outside [0.5, 3] s"
    bad = [stride()] + [stride(valid=False, reason=too_long)] * 3 + [stride()]
    assert feed(loop, bad) == []
    assert loop.counters.windows_discarded == 1
    # The next full window is a normal request whose samples are finite.
    request = window(loop, n=4)
    assert all(np.isfinite(s.x_next).all() for _, s in request.samples)


def test_transition_samples_link_consecutive_updates():
    loop = make_loop()
    r0 = window(loop, peak_error=(2.0, -1.0, 3.0, 0.5), duration_error=(0.02, 0, 0, 0))
    u0 = np.array([[0.5, -0.2, 0.1]] * 4)
    res0 = loop.complete(r0, u0)
    r1 = window(loop, peak_error=(1.0, 0, 0, 0))
    assert [p for p, _ in r1.samples] == [0, 1, 2, 3]
    for p, s in r1.samples:
        assert s.phase == p
        np.testing.assert_allclose(s.x, r0.x[p])
        np.testing.assert_allclose(s.u, u0[p])
        np.testing.assert_allclose(s.g, res0.cost[p])
        np.testing.assert_allclose(s.x_next, r1.x[p])
    # g = x' R_s x + u' R_a u with R_s = diag(1, 0.5), R_a = 1e-5 I.
    x = r0.x[0]
    np.testing.assert_allclose(res0.cost[0], x[0] ** 2 + 0.5 * x[1] ** 2 + 1e-5 * 0.3)


def test_actions_are_clipped_scaled_per_phase_and_bounded():
    loop = make_loop()
    request = window(loop)
    actions = np.array([[3.0, -5.0, 1.0], [-1.0, 0.0, 0.0], [0.5, 1.0, -2.0], [np.nan, 1.0, 0.0]])
    result = loop.complete(request, actions)
    np.testing.assert_allclose(result.u[0], [1.0, -1.0, 1.0])
    np.testing.assert_allclose(result.u[3], [0.0, 0.0, 0.0])  # non-finite row: no change
    assert loop.counters.nonfinite_actions == 1
    step = np.array(CONFIG.scaling.action_step)
    expected = INITIAL + result.u * step
    np.testing.assert_allclose(result.impedance, expected)
    assert step[2, 1] == 1.0 and step[0, 1] == 0.5  # theta_e steps 1 deg in SWF, 0.5 elsewhere
    # Pushing damping of SWF down repeatedly ends at the bound 0, clipped and counted
    # (STF off target, so that the trial does not succeed and finish first).
    for _ in range(10):
        result = loop.complete(window(loop, peak_error=(2.0, 0, 0, 0)),
                               [[0, 0, 0], [0, 0, 0], [0, 0, -1.0], [0, 0, 0]])
    assert result.impedance[2, 2] == 0.0
    assert loop.counters.bound_clips >= 1
    # On the bound the step took no effect: the result and the next sample say u = 0 there,
    # and the step that reached the bound reports the fraction of a unit it applied.
    assert result.u[2, 2] == 0.0 and result.cost[2] == pytest.approx(
        result.x[2] @ np.diag([1.0, 0.5]) @ result.x[2])
    following = loop.complete(window(loop, peak_error=(2.0, 0, 0, 0)), np.zeros((4, 3)))
    assert dict(following.samples)[2].u.tolist() == [0.0, 0.0, 0.0]
    assert ImpedanceSet.from_array(result.impedance).violation(BOUNDS) is None
    assert loop.impedance.as_array().tolist() == result.impedance.tolist()
    loop = make_loop()
    loop.complete(window(loop, peak_error=(2.0, 0, 0, 0)), [[0, 0, 0], [0, 0, 0], [0, 0, 0.3], [0, 0, 0]])
    before = loop.impedance.as_array()[2, 2]  # 8.3 unit steps above the bound
    steps = [loop.complete(window(loop, peak_error=(2.0, 0, 0, 0)),
                           [[0, 0, 0], [0, 0, 0], [0, 0, -1.0], [0, 0, 0]]).u[2, 2] for _ in range(10)]
    partial = [u for u in steps if -1.0 < u < 0.0]
    assert partial == [pytest.approx(-0.3)] and sum(steps) == pytest.approx(-before / step[2, 2])


def test_safety_reset_restores_initial_impedance_and_is_logged(caplog):
    loop = make_loop()
    loop.complete(window(loop), np.ones((4, 3)))
    assert not np.allclose(loop.impedance.as_array(), INITIAL)
    request = window(loop, peak_error=(0.0, 0.0, 8.5, 0.0))
    assert request.reset
    with caplog.at_level(logging.WARNING, logger="pice_tuner.update_loop"):
        result = loop.complete(request, np.ones((4, 3)))
    assert result.reset and np.allclose(result.impedance, INITIAL)
    np.testing.assert_allclose(result.u, 0.0)  # the action is not applied
    assert loop.counters.resets == 1 and loop.reset_log[0][0] == request.index
    assert "safety reset" in caplog.text and "+8.50 deg in phase 2" in caplog.text
    # The transition that starts at a reset is no consequence of an action: no sample.
    after = window(loop)
    assert after.samples == ()
    loop.complete(after, ZERO)
    # 7.9 deg is inside the safety range.
    assert not window(loop, peak_error=(-7.9, 0, 0, 0)).reset


def test_success_needs_8_of_10_updates_in_the_target_set():
    loop = make_loop()
    inside = {"peak_error": (1.4, -1.4, 1.0, 0.0), "duration_error": (0.029, -0.029, 0, 0)}
    outside = {"peak_error": (1.6, 0, 0, 0)}  # STF only, just outside +-1.5 deg
    pattern = [inside, outside, inside, inside, outside, inside, inside, inside, inside]
    results = [loop.complete(window(loop, **kw), ZERO) for kw in pattern]
    assert not any(r.success for r in results)  # only 9 updates so far
    r = loop.complete(window(loop, **inside), ZERO)  # 10th: STF 8 of 10, others 10 of 10
    assert r.phase_success.tolist() == [True] * 4 and r.success and r.finished
    assert r.in_target.all()

    loop = make_loop()
    pattern = [inside, outside, outside, inside, outside, inside, inside, inside, inside, inside]
    r = [loop.complete(window(loop, **kw), ZERO) for kw in pattern][-1]
    assert r.phase_success.tolist() == [False, True, True, True] and not r.success
    # Duration errors count too: 3.1 % is outside.
    loop = make_loop()
    r = [loop.complete(window(loop, duration_error=(0, 0, 0, 0.031)), ZERO) for _ in range(10)][-1]
    assert r.phase_success.tolist() == [True, True, True, False]


def test_latched_phase_success_versus_simultaneous():
    inside = {}
    stf_off = {"peak_error": (3.0, 0, 0, 0)}
    swe_off = {"peak_error": (0, 0, 0, 3.0)}
    # SWE is off during the first 10 updates, STF during the next 10.
    pattern = [swe_off] * 10 + [inside] * 8 + [stf_off] * 3 + [inside] * 5
    latched = make_loop()
    simultaneous = make_loop(CONFIG.model_copy(update={
        "loop": CONFIG.loop.model_copy(update={"latch_phase_success": False})}))
    successes = {}
    for name, loop in (("latched", latched), ("simultaneous", simultaneous)):
        for i, kw in enumerate(pattern):
            result = loop.complete(window(loop, **kw), ZERO)
            if result.success:
                successes[name] = i
                break
    # STF, STE, SWF succeed at update 9 and latch; SWE reaches 8 of 10 at update 17
    # while STF is still fine; the simultaneous rule also succeeds there.
    assert successes["latched"] == 17 and successes["simultaneous"] == 17
    # With STF failing at the moment SWE first succeeds, only the latched rule succeeds.
    pattern = [swe_off] * 10 + [inside] * 5 + [stf_off] * 3 + [inside] * 10
    results = {}
    for name, cfg_latch in (("latched", True), ("simultaneous", False)):
        loop = make_loop(CONFIG.model_copy(update={
            "loop": CONFIG.loop.model_copy(update={"latch_phase_success": cfg_latch})}))
        for i, kw in enumerate(pattern):
            if loop.complete(window(loop, **kw), ZERO).success:
                results[name] = i
                break
    assert results["latched"] < results["simultaneous"]


def test_cap_of_135_updates_finishes_the_trial():
    loop = make_loop()
    results = [loop.complete(window(loop, peak_error=(3.0, 0, 0, 0)), ZERO) for _ in range(135)]
    assert results[-1].finished and not results[-1].success
    assert not any(r.finished for r in results[:-1])
    assert loop.on_stride(stride()) is None and loop.counters.after_finish == 1


def test_complete_refuses_a_stale_request_and_wrong_shapes():
    loop = make_loop()
    request = window(loop)
    with pytest.raises(ValueError, match="shape"):
        loop.complete(request, np.zeros((4, 2)))
    loop.complete(request, ZERO)
    with pytest.raises(ValueError, match="not the pending request"):
        loop.complete(request, ZERO)
    with pytest.raises(ValueError, match="outside the bounds"):
        ImpedanceUpdateLoop(CONFIG, TARGETS, ImpedanceSet.from_array(INITIAL * [1, 1, 100]), BOUNDS)


def test_strides_during_a_pending_request_are_ignored_and_counted():
    loop = make_loop()
    request = window(loop)
    assert loop.on_stride(stride()) is None and loop.counters.while_pending == 1
    loop.complete(request, ZERO)


def test_serve_update_records_before_acting_and_bank_round_trips(tmp_path):
    bank = PolicyBank(CONFIG, seed=3)
    loop = make_loop()
    order = []

    class Spy:
        def record(self, phase, sample, reset=False):
            order.append(("record", phase))
            return bank.record(phase, sample, reset=reset)

        def act(self, phase, x):
            order.append(("act", phase))
            return bank.act(phase, x)

    rng = np.random.default_rng(0)
    for k in range(16):
        order.clear()
        request = window(loop, peak_error=tuple(rng.uniform(-3, 3, 4)),
                         duration_error=tuple(rng.uniform(-0.05, 0.05, 4)))
        result, events = serve_update(Spy(), loop, request)
        if k:
            assert order[:4] == [("record", p) for p in range(4)]
        assert order[-4:] == [("act", p) for p in range(4)]
        assert np.all(np.abs(result.u) <= 1.0)
    # 15 samples per phase were recorded: each phase ran its first batch (update or stop).
    assert len(bank.events) == 4 and {p for p, _ in bank.events} == {0, 1, 2, 3}
    assert bank.version == sum(e.kind == "update" for _, e in bank.events)
    H = bank.snapshot()
    assert H.shape == (4, 5, 5) and all(np.linalg.eigvalsh(h).min() >= -1e-9 for h in H)
    bank.save(tmp_path / "policies.npz")
    loaded = PolicyBank.load(tmp_path / "policies.npz", CONFIG)
    np.testing.assert_allclose(loaded.snapshot(), H)
    assert loaded.version == bank.version and loaded.seed == 3
    assert len(loaded.training_data()) == 60
    # Same seed, same states: same actions (determinism).
    x = np.array([0.3, -0.1])
    np.testing.assert_allclose(PolicyBank(CONFIG, seed=9).act(1, x), PolicyBank(CONFIG, seed=9).act(1, x))


def test_pretrain_then_load_and_bad_policy_files(tmp_path):
    rng = np.random.default_rng(1)
    n = 105
    x = rng.uniform(-1, 1, (4 * n, 2))
    u = rng.uniform(-1, 1, (4 * n, 3))
    x_next = 0.8 * x + 0.2 * u[:, :2]
    g = (x ** 2 * [1.0, 0.5]).sum(axis=1)
    data = SampleSet(np.repeat(np.arange(4), n).astype(np.int8), x, u, g, x_next)
    bank = PolicyBank(CONFIG, seed=0)
    results = bank.pretrain(data)
    assert all(r.iterations >= 1 for r in results)
    np.testing.assert_allclose(bank.snapshot(), np.stack([r.H for r in results]))
    assert bank.meta["source"] == "offline"
    path = tmp_path / "pre.npz"
    bank.save(path)
    assert len(PolicyBank.load(path).training_data()) == 4 * n
    np.savez(tmp_path / "bad.npz", H=np.zeros((4, 5, 5)))
    with pytest.raises(ValueError, match="missing array"):
        PolicyBank.load(tmp_path / "bad.npz")
    with np.load(path) as f:
        arrays = dict(f)
    arrays["H"] = -np.ones((4, 5, 5)) * np.eye(5)
    np.savez(tmp_path / "neg.npz", **arrays)
    with pytest.raises(ValueError, match="not PSD"):
        PolicyBank.load(tmp_path / "neg.npz")


def test_malformed_tuner_config_is_refused_naming_the_field(tmp_path):
    text = (CONFIG_PATH := tmp_path / "tuner.yaml")
    source = (load_tuner_config.__globals__["DEFAULT_CONFIG_PATH"]).read_text()
    text.write_text(source.replace("success_required: 8", "success_required: 12"))
    with pytest.raises(ConfigError, match="loop: .*success_required must not exceed"):
        load_tuner_config(CONFIG_PATH)
    text.write_text(source.replace("reactivation_required: 8", "reactivation_required: 11"))
    with pytest.raises(ConfigError, match="online: .*reactivation_required must not exceed"):
        load_tuner_config(CONFIG_PATH)
    text.write_text(source.replace("alpha: 0.9", "alpha: 1.5"))
    with pytest.raises(ConfigError, match="pice.alpha"):
        load_tuner_config(CONFIG_PATH)
    text.write_text(source + "\nextra: 1\n")
    with pytest.raises(ConfigError, match="extra"):
        load_tuner_config(CONFIG_PATH)
    text.write_text(source.replace("  update_check: none", "  refused_update: redo\n  update_check: none"))
    with pytest.raises(ConfigError, match="online.refused_update"):
        load_tuner_config(CONFIG_PATH)
    for bad in ("1.5", "-0.1", "clipped"):
        text.write_text(source.replace(
            "  cost_floor: false", f"  saturated_weight: {bad}\n  cost_floor: false"))
        with pytest.raises(ConfigError, match="pice.saturated_weight"):
            load_tuner_config(CONFIG_PATH)
    text.write_text(source.replace("  cost_floor: false", "  saturated_weight: 0.0\n  cost_floor: false"))
    assert load_tuner_config(CONFIG_PATH).pice_config().saturated_weight == 0.0


def test_the_default_preset_is_the_seeds_method_and_presets_are_named():
    seed = load_tuner_config()
    # The lab's action steps (pice-parameters.md), u = pi(x), Algorithm 2's batch, no re-activation.
    np.testing.assert_array_equal(seed.action_step, [[0.05, 0.5, 0.0005]] * 2 + [[0.05, 1.0, 0.0005]]
                                  + [[0.05, 0.5, 0.0005]])
    online = seed.online_config()
    assert online.exploration_sd == 0.0 and online.evaluation_data == "batch"
    assert online.reactivation_threshold is None and online.target_box is None
    assert not seed.pice_config().cost_floor
    assert CONFIG.pice_config().cost_floor and CONFIG.online.exploration_sd > 0.0
    with pytest.raises(ConfigError, match="unknown tuner preset 'paper'; known: seed, calibrated"):
        load_tuner_config(preset="paper")
    with pytest.raises(ConfigError, match="not both"):
        load_tuner_config(load_tuner_config.__globals__["DEFAULT_CONFIG_PATH"], preset="calibrated")


def test_reactivation_box_is_the_loops_target_set_in_scaled_states():
    loop, scale = CONFIG.loop, CONFIG.state_scale
    box = CONFIG.online_config().target_box
    np.testing.assert_allclose(box, [loop.tolerance_peak_deg, loop.tolerance_duration_fraction] / scale)
    cost_only = CONFIG.online.model_copy(update={"reactivate_off_target": False})
    off = CONFIG.model_copy(update={"online": cost_only})
    assert off.online_config().target_box is None


# Issue 23: the loop's failure modes.


def missing_stride(phase: int, t: float = 0.0) -> StrideFeatures:
    """A stride in which ``phase`` never happened (the tracker's NaN feature and reason)."""
    s = stride(t=t)
    P = list(s.peak_angle_deg)
    P[phase] = math.nan
    name = ("STF", "STE", "SWF", "SWE")[phase]
    return StrideFeatures(s.t_start, s.duration_s, tuple(P), s.peak_time_s, s.duration_fraction, False,
                          f"missing phase(s): {name}")


def test_a_phase_missing_from_most_strides_is_a_counted_safety_reset(caplog):
    loop = make_loop()
    loop.complete(window(loop), np.ones((4, 3)))  # tuned away from the initial impedance
    # STE missing in 3 of 4 strides: no valid feature to average, before this only discarded.
    request = feed(loop, [stride()] + [missing_stride(1)] * 3 + [stride()])
    assert len(request) == 1 and request[0].reset
    assert request[0].reset_reason == "phase 1 (STE) missing in 3 of 4 strides"
    assert request[0].samples == ()  # nothing measurable to learn from
    bank = PolicyBank(CONFIG, seed=0)
    with caplog.at_level(logging.WARNING, logger="pice_tuner.update_loop"):
        result, _ = serve_update(bank, loop, request[0])
    assert result.reset and np.allclose(result.impedance, INITIAL)
    assert result.reset_reason == request[0].reset_reason and result.end_reason == ""
    assert loop.counters.resets == 1 and loop.counters.missing_phase_resets == 1
    assert loop.counters.windows_discarded == 0 and loop.counters.nonfinite_actions == 0
    assert "missing in 3 of 4 strides" in caplog.text
    assert not result.in_target.any()  # a window without a phase is never in the target set
    # The /tuner/update values carry the reason.
    from pice_tuner.update_node import summary_values

    assert summary_values(result)["reset_reason"] == "phase 1 (STE) missing in 3 of 4 strides"
    # The next window is measured again; it completes no sample from the reset.
    after = window(loop)
    assert after.samples == () and not after.reset
    # Missing in 2 of 4 (not most) is no safety event: the two valid strides are averaged.
    loop.complete(after, np.ones((4, 3)))
    half = feed(loop, [stride()] + [missing_stride(1), stride(), missing_stride(1), stride()])[0]
    assert not half.reset and half.n_valid == 2


def test_an_unsafe_initial_impedance_ends_the_trial_as_infeasible_instead_of_resetting_for_ever():
    loop = make_loop()
    # The first window, measured under the initial impedance, is outside the safety range.
    result = loop.complete(window(loop, peak_error=(11.8, 0, 0, 0)), ZERO)
    assert result.reset and result.finished and not result.success
    assert result.end_reason == "infeasible" and loop.end_reason == "infeasible"
    assert "initial impedance is not safe" in result.end_message
    assert "+11.80 deg in phase 0 (STF) outside +-8 deg" in result.end_message
    assert loop.on_stride(stride()) is None and loop.counters.after_finish == 1
    # After a reset the impedance is the initial one again: a second safety event under it ends too.
    loop = make_loop()
    loop.complete(window(loop), np.ones((4, 3)))
    first = loop.complete(window(loop, peak_error=(0, 0, 8.5, 0)), ZERO)
    assert first.reset and not first.finished
    again = loop.complete(window(loop, peak_error=(0, 0, 8.5, 0)), ZERO)
    assert again.end_reason == "infeasible" and again.finished
    # A missing phase under the initial impedance is refused the same way.
    loop = make_loop()
    request = feed(loop, [stride()] + [missing_stride(3)] * 4)[0]
    result = loop.complete(request, ZERO)
    assert result.end_reason == "infeasible" and "phase 3 (SWE) missing in 4 of 4" in result.end_message


def test_every_finished_trial_states_its_reason():
    loop = make_loop()
    results = [loop.complete(window(loop), ZERO) for _ in range(10)]
    assert [r.end_reason for r in results] == [""] * 9 + ["success"]
    assert "after 10 updates" in results[-1].end_message
    loop = make_loop(CONFIG.model_copy(update={"loop": CONFIG.loop.model_copy(update={"max_updates": 3})}))
    results = [loop.complete(window(loop, peak_error=(3.0, 0, 0, 0)), ZERO) for _ in range(3)]
    assert [r.end_reason for r in results] == ["", "", "cap"]
    assert "update cap of 3 reached without success (phases succeeded: none" in results[-1].end_message
    from pice_tuner.update_node import summary_text, summary_values

    assert summary_values(results[-1])["end_reason"] == "cap"
    assert "ended: cap: update cap of 3" in summary_text(results, loop)
