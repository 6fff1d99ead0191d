"""The node graph as separate processes over real DDS (issue 5, tests 1, 3 and 4).

One lockstep run of ``kneesim launch --updates 6`` (plant, fsm_ic,
impedance_update, pice_policy_server, recorder) is watched by an independent
plain-rclpy subscriber process (``tests/graph_probe.py``) and then compared
with the in-process fast path (``kneesim.sim.tuning.run_trial``) and replayed from
its first ``REPLAY_SIM_S`` seconds of walking into a fresh ``fsm_ic``. Each run has its own
``ROS_DOMAIN_ID``.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from kneesim_core.codecs import decode_status
from test_graph_bad_input import FSM_IC

import knee_fsm_ic
from kneesim_core import contract as c

UPDATES = 6  # about 40 s of walking (AB1, seed 0: no safety reset in the first 10 updates either)
COMPOSED_UPDATES = 3  # of the composed pair's run (--compose), compared with the first of UPDATES
SEED = 0
REPLAY_SIM_S = 12.0  # of simulated walking (~9 strides), replayed at rate 1
PROBE = Path(__file__).parent / "graph_probe.py"
BIN = Path(sys.executable).parent
SAMPLE_TOPICS = [t.name for t in c.TOPICS if t.rate == "sample"]
UPDATE_TOPICS = [c.IMPEDANCE_COMMAND.name, c.PICE_REQUEST.name, c.PICE_ACTION.name, c.TUNER_UPDATE.name]


def domain_id(offset: int) -> int:
    """A domain id of its own for this test process (0..101 are valid with Fast DDS)."""
    return 1 + (os.getpid() * 3 + offset) % 100


def ros_env(domain: int) -> dict[str, str]:
    return {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
            "PYTHONUNBUFFERED": "1"}


def start_probe(out: Path, env: dict[str, str], topics: list[str] | None = None,
                progress: Path | None = None) -> subprocess.Popen:
    argv = [sys.executable, str(PROBE), "--out", str(out)] + (["--topics", *topics] if topics else [])
    argv += ["--progress", str(progress)] if progress else []
    probe = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, text=True)
    assert probe.stdout.readline().strip() == "ready"
    return probe


def wait_for_count(progress: Path, topic: str, count: int, stall_s: float = 20.0) -> None:
    """Until the probe has ``count`` messages of ``topic``, or its count stood still ``stall_s``."""
    seen, since = -1, time.monotonic()
    while seen < count and time.monotonic() - since < stall_s:
        now = json.loads(progress.read_text())["counts"][topic] if progress.exists() else 0
        if now != seen:
            seen, since = now, time.monotonic()
        time.sleep(0.25)


def wait_for_publishers(progress: Path, topics: list[str], timeout_s: float = 60.0) -> None:
    """Until the probe's subscription of each of ``topics`` has matched a publisher."""
    end = time.monotonic() + timeout_s
    while True:
        publishers = json.loads(progress.read_text())["publishers"] if progress.exists() else {}
        if all(publishers.get(topic, 0) > 0 for topic in topics):
            return
        assert time.monotonic() < end, f"the probe matched no publisher of some of {topics}: {publishers}"
        time.sleep(0.1)


def stop_probe(probe: subprocess.Popen, out: Path) -> dict:
    probe.send_signal(signal.SIGINT)
    assert probe.wait(timeout=60) == 0
    return json.loads(out.read_text())


@dataclass
class GraphRun:
    rc: int
    output: str
    probe: dict
    bag: Path | None


@pytest.fixture(scope="module")
def graph_run(tmp_path_factory) -> GraphRun:
    tmp = tmp_path_factory.mktemp("graph")
    env = ros_env(domain_id(0))
    probe = start_probe(tmp / "probe.json", env)
    try:
        launch = subprocess.run(
            [str(BIN / "kneesim"), "launch", "--updates", str(UPDATES), "--seed", str(SEED),
             "--bag-dir", str(tmp / "bags")],
            env=env, capture_output=True, text=True, timeout=900)
    finally:
        data = stop_probe(probe, tmp / "probe.json")
    output = launch.stdout + launch.stderr
    bag = next((Path(line.split(": ", 1)[1]) for line in launch.stdout.splitlines()
                if line.startswith("bag: ")), None)
    return GraphRun(launch.returncode, output, data, bag)


def test_launch_runs_updates_and_every_topic_is_seen_at_its_rate(graph_run):
    assert graph_run.rc == 0, graph_run.output[-3000:]
    assert f"tuning summary: {UPDATES} updates" in graph_run.output
    counts, stamps, types = graph_run.probe["counts"], graph_run.probe["stamps"], graph_run.probe["types"]
    # Every contract topic exists with the contract's type, and nothing else on that name.
    for topic in c.TOPICS:
        assert types.get(topic.name) == [topic.type], (topic.name, types.get(topic.name))

    # Per-sample topics: one message per plant sample, stamped k * 1 ms, in order, no repeats.
    # The probe is one more subscriber competing for 2 cores; reliable keep-last drops what it
    # has not taken 10 s of samples later, which it may miss on a loaded machine: up to 2 % of a
    # topic may be missing at the probe (exact counts are the recorder's test, issue 5 test 2).
    # Samples the plant published: the latest stamp of any per-sample topic (any one topic's
    # last samples may be among those the probe lost).
    n = max(stamps[name][-1] for name in SAMPLE_TOPICS) // 1_000_000
    assert stamps[c.JOINT_STATE.name][0] == 1_000_000  # the plant's first sample, t = 1 ms
    assert n > UPDATES * 4 * 1000  # at least 4 strides (> 1 s each) per update
    for name in SAMPLE_TOPICS:
        seen = stamps[name]
        steps = np.diff(seen)
        assert (steps >= 1_000_000).all() and (steps % 1_000_000 == 0).all(), name
        assert 0.98 * n <= counts[name] <= n, (name, counts[name], n)
        # Every topic runs to the end of the run. The last samples are the ones a lagging probe
        # is most likely to lose: SIGINT shuts a writer's context down with samples not yet
        # acknowledged (seen: 0.29 s of /knee/joint_state), so allow 1 s of tail.
        assert seen[-1] >= (n - 1000) * 1_000_000, (name, seen[-1], n)
    sim_s = n * 1e-3
    # /clock at rate_hz / clock_decimation = 100 Hz of sim time. Keep-last 100: only the latest
    # time matters, so a subscriber that stalls for over 100 ticks may miss some, never samples.
    assert 0.97 * sim_s * 100 <= counts[c.CLOCK.name] <= sim_s * 100 + 1
    # Gait: 4 transitions and 2 ground-truth events per stride, strides of 0.9 .. 1.6 s.
    strides = sum(e["message"] == "heel_strike" for e in graph_run.probe["data"][c.TRUTH_EVENT.name])
    assert sim_s / 1.6 <= strides <= sim_s / 0.9
    assert abs(counts[c.TRUTH_EVENT.name] - 2 * strides) <= 2
    assert abs(counts[c.GAIT_EVENT.name] - 4 * strides) <= 4
    # /knee/phase is latched with depth 1 (a state, not a stream): the start phase, which the first
    # sample gives (no placeholder before it), then each change, of which a stalled subscriber keeps
    # only the latest.
    phases = graph_run.probe["data"][c.PHASE.name]
    events = graph_run.probe["data"][c.GAIT_EVENT.name]
    assert 0.97 * counts[c.GAIT_EVENT.name] <= len(phases) <= counts[c.GAIT_EVENT.name] + 1
    assert phases[0] == events[0]["from"] and phases[-1] == events[-1]["to"]
    # One message per update on each update topic, indices in order.
    for name in UPDATE_TOPICS:
        assert counts[name] == UPDATES, name
    assert [d[-1] for d in graph_run.probe["data"][c.IMPEDANCE_COMMAND.name]] == list(range(UPDATES))
    assert [d[0] for d in graph_run.probe["data"][c.PICE_ACTION.name]] == list(range(UPDATES))
    # /knee/impedance: the initial set (index -1), then each update once it is in force.
    in_force = [d[-1] for d in graph_run.probe["data"][c.IMPEDANCE.name]]
    assert in_force[0] == -1 and in_force[1:] == list(range(len(in_force) - 1))
    assert len(in_force) >= UPDATES  # the last update may be made after the plant stopped
    assert counts[c.PICE_POLICY.name] >= 1 and graph_run.probe["data"][c.PICE_POLICY.name][0][0] == 0
    assert counts[c.FAULT.name] == 0, graph_run.probe["data"][c.FAULT.name]


def test_graph_and_in_process_trial_make_the_same_updates(graph_run):
    """Lockstep over DDS and the fast path give bit-identical impedance updates (tolerance 0).

    Both run the same objects on the same samples: the stamps map back to the
    plant's exact times, doubles cross DDS unchanged, and a queued update takes
    effect at the next heel strike in both (it reaches fsm_ic well within the
    stride it was computed in).
    """
    from knee_fsm_ic.settings import load_controller_config
    from kneesim.sim.tuning import run_trial
    from pice_tuner.config import load_tuner_config
    from pice_tuner.policy_bank import PolicyBank

    assert graph_run.rc == 0, graph_run.output[-3000:]
    # fsm_ic starts from the controller configuration's impedance, as the fast path does here.
    initial = load_controller_config().impedance.to_set()
    trial = run_trial("AB1", "treadmill", SEED, PolicyBank(load_tuner_config(), seed=SEED), initial,
                      max_updates=UPDATES, detector="ds")
    fast = np.array([r.impedance.ravel() for r in trial.updates])
    graph = np.array(graph_run.probe["data"][c.IMPEDANCE_COMMAND.name])[:, :12]
    assert fast.shape == graph.shape == (UPDATES, 12)
    np.testing.assert_array_equal(graph, fast)
    summaries = graph_run.probe["data"][c.TUNER_UPDATE.name]
    assert [s["reset"] == "True" for s in summaries] == [r.reset for r in trial.updates]
    assert [float(s["t"]) for s in summaries] == [r.t for r in trial.updates]
    # Why an update reset and why the trial ended travel on /tuner/update too (issue 23). The
    # node runs to its 135-update cap and was stopped after UPDATES; the fast trial's cap is UPDATES.
    assert [s["reset_reason"] for s in summaries] == [r.reset_reason for r in trial.updates]
    assert [s["end_reason"] for s in summaries] == [""] * UPDATES
    assert [r.end_reason for r in trial.updates] == [""] * (UPDATES - 1) + ["cap"]


def test_composed_pair_makes_the_same_updates_as_separate_processes_and_the_fast_path(graph_run, tmp_path):
    """``kneesim launch --compose``: plant and fsm_ic as two nodes of one process, on one executor.

    Same seed, same nodes by name (the plant waits for fsm_ic by name, the
    others for both): the updates, their times and their resets are those of the
    separate-process graph (``graph_run``), which are the fast path's
    (``test_graph_and_in_process_trial_make_the_same_updates``), bit for bit.
    """
    assert graph_run.rc == 0, graph_run.output[-3000:]
    env = ros_env(domain_id(2))
    probe = start_probe(tmp_path / "composed.json", env, [c.IMPEDANCE_COMMAND.name, c.TUNER_UPDATE.name,
                                                          c.FAULT.name])
    try:
        launch = subprocess.run(
            [str(BIN / "kneesim"), "launch", "--compose", "--updates", str(COMPOSED_UPDATES),
             "--seed", str(SEED), "--no-bag"], env=env, capture_output=True, text=True, timeout=300)
    finally:
        composed = stop_probe(probe, tmp_path / "composed.json")
    output = launch.stdout + launch.stderr
    assert launch.returncode == 0, output[-3000:]
    assert f"tuning summary: {COMPOSED_UPDATES} updates" in output
    updates = np.array(composed["data"][c.IMPEDANCE_COMMAND.name])
    separate = np.array(graph_run.probe["data"][c.IMPEDANCE_COMMAND.name])[:COMPOSED_UPDATES]
    assert updates.shape == (COMPOSED_UPDATES, 13)
    np.testing.assert_array_equal(updates, separate)
    summaries = composed["data"][c.TUNER_UPDATE.name]
    separate_summaries = graph_run.probe["data"][c.TUNER_UPDATE.name][:COMPOSED_UPDATES]
    assert [(s["t"], s["reset"]) for s in summaries] == [(s["t"], s["reset"]) for s in separate_summaries]
    assert composed["counts"][c.FAULT.name] == 0, composed["data"][c.FAULT.name]


def bag_seconds_until(bag: Path, sim_s: float) -> float:
    """Bag (wall-clock) seconds from the bag's start to the first joint state stamped ``sim_s``.

    The bag's clock is the recorder's wall clock, so how much walking a window of it holds
    depends on how fast the graph ran (0.3x to 2x real time on the same 2-core machine); the
    replay asks for a window of walking instead.
    """
    from kneesim.ros_tools.bag import info, read_messages

    start = info(bag).start_ns
    for _, log_ns, msg in read_messages(bag, [c.JOINT_STATE.name]):
        if msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec >= sim_s:
            return (log_ns - start) * 1e-9
    raise AssertionError(f"{bag} holds less than {sim_s} s of walking")


def test_replaying_the_sensor_topics_reproduces_the_phase_sequence(graph_run, tmp_path):
    assert graph_run.bag is not None and graph_run.bag.exists(), graph_run.output[-2000:]
    env = ros_env(domain_id(1))
    progress = tmp_path / "replay_counts.json"
    probe = start_probe(tmp_path / "replay.json", env, [c.GAIT_EVENT.name, c.FSM_STATE.name], progress)
    fsm_log = tmp_path / "fsm_ic.log"  # a file: an unread pipe that fills up would block fsm_ic
    with open(fsm_log, "w") as log:
        fsm = subprocess.Popen([*FSM_IC, "--params-file",
                                str(Path(knee_fsm_ic.__file__).parent / "config" / "fsm_node.yaml"),
                                "-p", "sensor_publisher:=kneesim_bag_player"],
                               env=env, stdout=subprocess.DEVNULL, stderr=log)
    try:
        # The player waits for fsm_ic to subscribe, not for the probe to hear fsm_ic: on CI
        # (stop 15) the probe missed fsm_ic's first 1.6 s of answers, as if it matched late.
        wait_for_publishers(progress, [c.GAIT_EVENT.name, c.FSM_STATE.name])
        play = subprocess.run([str(BIN / "kneesim"), "bag", "play", str(graph_run.bag), "--rate", "1",
                               "--playback-duration", str(bag_seconds_until(graph_run.bag, REPLAY_SIM_S)),
                               "--topics", *c.SENSOR_TOPICS,
                               "--wait-for-subscribers", "20", "--delay", "1"],
                              env=env, capture_output=True, text=True, timeout=600)
        played = dict(re.findall(r"^  (\S+): (\d+)$", play.stdout, re.MULTILINE))
        # Complete samples: the window may end between a sample's joint state and its wrench.
        sensor_samples = min(int(played.get(name, 0)) for name in c.SENSOR_TOPICS)
        # fsm_ic may still be working through its queue when the player is done: stopping it
        # then would lose the answers, not test them.
        wait_for_count(progress, c.FSM_STATE.name, sensor_samples)
    finally:
        fsm.send_signal(signal.SIGINT)
        fsm_rc = fsm.wait(timeout=30)
        replay = stop_probe(probe, tmp_path / "replay.json")
    assert play.returncode == 0, play.stdout + play.stderr
    assert fsm_rc == 0, fsm_log.read_text()[-2000:]

    from rosbags.highlevel import AnyReader

    # Every replayed sample was answered.
    answered = replay["stamps"][c.FSM_STATE.name]
    assert replay["counts"][c.FSM_STATE.name] == sensor_samples, \
        (f"first answer at {answered[0] * 1e-9 if answered else None} s; "
         f"largest gap {max(np.diff(answered), default=0) * 1e-9} s", fsm_log.read_text()[-2000:])
    last_t = replay["stamps"][c.FSM_STATE.name][-1] * 1e-9  # the last replayed sample's time [s]
    recorded = []
    with AnyReader([graph_run.bag]) as reader:
        events = [conn for conn in reader.connections if conn.topic == c.GAIT_EVENT.name]
        for conn, _, raw in reader.messages(connections=events):
            status = decode_status(reader.deserialize(raw, conn.msgtype))
            values = status.values
            if float(values["t"]) <= last_t + 1e-9:
                recorded.append((values["t"], status.message))
    replayed = [(e["t"], e["message"]) for e in replay["data"][c.GAIT_EVENT.name]]
    assert len(recorded) > 4 * 8
    assert replayed == recorded
