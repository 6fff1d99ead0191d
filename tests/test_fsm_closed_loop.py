"""The FSM impedance controller closed with the plant (issue 3, "tests that measure" 2).

Every shipped subject walks 60 s on both tasks with the Dempster-Shafer FSM and its
default impedance (``config/controller.yaml``). One walk per subject and task is shared
by the tests of this module (about 8 x 60 s of simulation at ~20x real time).
"""

from __future__ import annotations

import numpy as np
import pytest
from gait_sim.plant import Plant
from gait_sim.subject import gait_timing, subject_names
from knee_fsm_ic.impedance import Phase
from kneesim.cli import build_parser, main
from kneesim.sim.walk import WalkLog, detection_report, stride_table, walk

SECONDS = 60.0
TASKS = ("treadmill", "level_ground")
MAX_MEDIAN_ERROR_S = 0.020
MAX_ERROR_S = 0.050  # no single event far off, though within the 150 ms pairing tolerance
CASES = [(subject, task) for subject in subject_names() for task in TASKS]


@pytest.fixture(scope="module", params=CASES, ids=[f"{s}-{t}" for s, t in CASES])
def walked(request: pytest.FixtureRequest) -> tuple[Plant, WalkLog]:
    subject, task = request.param
    return walk(subject, task, SECONDS, seed=0, detector="ds")


@pytest.fixture
def session(walked: tuple[Plant, WalkLog]) -> WalkLog:
    return walked[1]


def test_walks_sixty_seconds_without_faults(session: WalkLog) -> None:
    assert session.fell_at is None, f"fell at {session.fell_at} s"
    assert session.t[-1] == pytest.approx(SECONDS)
    assert session.faults == []  # no timeout, no safe mode, no sensor fault


def test_phases_cycle_in_order_in_every_stride(session: WalkLog) -> None:
    events = session.events
    assert all(e.from_phase is not None and e.to_phase is e.from_phase.next() for e in events)
    # The stride tracker marks a cycle invalid unless it holds exactly STF, STE, SWF, SWE.
    assert session.strides and all(s.valid for s in session.strides), [
        s.reason for s in session.strides if not s.valid
    ]
    heel_strikes = session.detected(Phase.STF)
    assert len(session.strides) == heel_strikes.size - 1
    # Exactly one entry to every phase between consecutive detected heel strikes.
    entries = np.array([e.t for e in events])
    for start, end in zip(heel_strikes[:-1], heel_strikes[1:], strict=True):
        inside = [e.to_phase for e, t in zip(events, entries, strict=True) if start <= t < end]
        assert inside == [Phase.STF, Phase.STE, Phase.SWF, Phase.SWE], (start, inside)


def test_a_fresh_trial_starts_at_no_more_torque_than_a_settled_swing(session: WalkLog) -> None:
    """Issue 24: the plant starts a trial unloaded with the knee at its swing peak (55 deg), and
    an FSM that started in STF commanded STF's stiff stance spring there: -80 Nm (saturated)
    for the first 20 ms. Started in the phase its first sample gives (SWF), the first 50 ms
    stay within the largest torque the same walk applies in SWF once settled (after 5 s):
    18.6-23.3 Nm over the shipped subjects and tasks, against 10.2 Nm in the first 50 ms."""
    t, torque, phase = np.array(session.t), np.abs(session.torque), np.array(session.phase)
    assert phase[0] == Phase.SWF
    settled_swing = torque[(t > 5.0) & (phase == Phase.SWF)].max()
    start = torque[t <= 0.050].max()
    print(f"\nfirst 50 ms max |torque| {start:.1f} Nm, settled SWF max {settled_swing:.1f} Nm")
    assert start <= settled_swing


def test_heel_strike_and_toe_off_match_the_ground_truth(session: WalkLog) -> None:
    """STE -> SWF fires at toe-off (the foot leaves the ground), SWE -> STF at heel strike."""
    report = detection_report(session)
    for name, match in report.items():
        errors = 1e3 * match.errors_s
        print(
            f"\n{name}: {errors.size} matched, {match.missed} missed, {match.extra} extra; "
            f"error median {np.median(errors):+.1f} ms, |error| median "
            f"{1e3 * match.median_abs_error_s:.1f} ms, max {np.abs(errors).max():.1f} ms"
        )
        assert (match.missed, match.extra) == (0, 0), name
        assert match.errors_s.size >= 0.8 * SECONDS / 1.6  # strides last 1.0-1.6 s
        assert match.median_abs_error_s <= MAX_MEDIAN_ERROR_S, name
        assert np.abs(match.errors_s).max() <= MAX_ERROR_S, name


def test_prosthetic_toe_off_at_the_stance_fraction_of_the_speed(walked: tuple[Plant, WalkLog]) -> None:
    """The prosthetic foot leaves the ground where the speed's stance fraction says (Winter's
    61 % at 1.43 m/s, 65-68 % at 0.6 m/s: gait_sim.subject.SPEED_TIMING), every stride."""
    plant, log = walked
    stance = np.array([r["stance_fraction"] for r in stride_table(log, plant.body_weight)[1:]])
    expected = gait_timing(plant.task.speed_m_s, plant.subject.gait.cadence_scale)[1]
    print(f"\nstance {stance.mean():.3f} +- {stance.std():.3f} ({stance.min():.3f}-{stance.max():.3f}), "
          f"expected {expected:.3f}")
    assert np.all(np.abs(stance - expected) < 0.06), (stance.min(), stance.max(), expected)
    assert abs(stance.mean() - expected) < 0.03, (stance.mean(), expected)


@pytest.mark.parametrize("detector", ["ds", "reference"])
def test_kneesim_walk_command(tmp_path, capsys: pytest.CaptureFixture[str], detector: str) -> None:
    assert build_parser().parse_args(["walk"]).detector == "ds"  # the FSM by default
    argv = ["walk", "--subject", "TF1", "--seconds", "5", "--out", str(tmp_path)]
    assert main([*argv, "--detector", detector]) == 0
    out = capsys.readouterr().out
    assert "P_STF" in out and "strides:" in out  # the per-stride table
    assert ("detected heel strike (ds) vs ground truth" in out) == (detector == "ds")
    for kind in ("walk", "features"):
        png = tmp_path / f"{kind}_TF1_treadmill_{detector}.png"
        assert png.stat().st_size > 10_000, png
