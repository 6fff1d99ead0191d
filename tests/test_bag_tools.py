"""``kneesim bag play`` and ``kneesim topic list|echo|hz`` against real processes over Fast DDS."""

from __future__ import annotations

import itertools
import json
import os
import re
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import yaml
from kneesim.ros_tools.bag import info
from kneesim.ros_tools.topic import interval_stats, to_yaml
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from kneesim_core import contract as c

_domains = itertools.count()

# Subscribes the given topics (contract QoS), prints one JSON line per topic with
# the receive times [ns] and contents once `expected` messages came or after `timeout`.
SUBSCRIBER = textwrap.dedent("""
    import json, sys, time, rclpy
    from kneesim_core import contract as c
    expected, timeout, names = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3:]
    rclpy.init()
    node = rclpy.create_node("test_subscriber")
    got = {name: [] for name in names}
    def keep(name):
        def cb(msg, info):
            value = (msg.position[0] if hasattr(msg, "position") else
                     msg.clock.sec * 10**9 + msg.clock.nanosec if hasattr(msg, "clock") else msg.data)
            got[name].append((info["source_timestamp"], value))  # when the player wrote it
        return cb
    # Deep queues: the test counts every message, /clock's keep_last 10 would drop some under load.
    subs = [node.create_subscription(c.msg_type(t.type), t.name, keep(t.name),
                                     c.qos_profile(c.Qos(1000, transient_local=t.qos.transient_local)))
            for t in c.TOPICS if t.name in names]
    print("ready", flush=True)
    end = time.monotonic() + timeout
    while time.monotonic() < end and sum(map(len, got.values())) < expected:
        rclpy.spin_once(node, timeout_sec=0.05)
    print(json.dumps(got), flush=True)
    node.destroy_node()
    rclpy.shutdown()
""")

# Publishes /knee/joint_state at rate_1 and /knee/fsm/state at rate_2 for `seconds`.
# Each `kneesim topic` run takes 7-11 s to start at load ~9 on two cores (measured), so the
# test's five runs outlasted a 40 s publisher and the last `hz` found no publisher: it runs
# until the test kills it, PUBLISH_S at most.
RATE_PUBLISHER = textwrap.dedent("""
    import sys, time, rclpy
    from kneesim_core import contract as c
    rate_1, rate_2, seconds = map(float, sys.argv[1:4])
    rclpy.init()
    node = rclpy.create_node("test_rate_publisher")
    js_pub, fa_pub, ph_pub = (node.create_publisher(c.msg_type(t.type), t.name, c.qos_profile(t.qos))
                              for t in (c.JOINT_STATE, c.FSM_STATE, c.PHASE))
    ph_pub.publish(c.msg_type(c.PHASE.type)(data="STE"))
    print("ready", flush=True)
    JS, FA = c.msg_type(c.JOINT_STATE.type), c.msg_type(c.FSM_STATE.type)
    t0, k, j = time.monotonic(), 0, 0
    while time.monotonic() - t0 < seconds:
        now = time.monotonic() - t0
        if now >= k / rate_1:
            msg = JS(name=[c.JOINT_NAME], position=[float(k)])
            msg.header.stamp.sec, msg.header.stamp.nanosec = c.stamp_of(k / rate_1)
            js_pub.publish(msg)
            k += 1
        if now >= j / rate_2:
            fa_pub.publish(FA(data=[j / rate_2, 0.0, 0.0, 0.0, 0.0, 0.0]))
            j += 1
        time.sleep(max(0.0, min(k / rate_1, j / rate_2) - (time.monotonic() - t0)))
""")


PUBLISH_S = 600


@pytest.fixture
def ros_env() -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(1 + (os.getpid() * 3 + 50 + next(_domains)) % 100)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return env


def kneesim(args: list[str], env: dict[str, str], timeout: float = 60) -> subprocess.CompletedProcess:
    """Run ``kneesim ARGS``; if it outlasts ``timeout``, fail with where each of its threads was.

    A player once hung for the whole minute in a full run, with nothing on its
    pipes. Unbuffered output and faulthandler's dump on SIGABRT say where next time.
    """
    command = [sys.executable, "-X", "faulthandler", "-m", "kneesim.cli", *args]
    proc = subprocess.Popen(command, env={**env, "PYTHONUNBUFFERED": "1"}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        stdout, stderr = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGABRT)
        try:
            stdout, stderr = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            stdout, stderr = proc.communicate()
        pytest.fail(f"kneesim {' '.join(args)} still running after {timeout} s\n"
                    f"stdout:\n{stdout}\nstderr (threads at SIGABRT):\n{stderr}")
    return subprocess.CompletedProcess(command, proc.returncode, stdout, stderr)


def _qos(latched: bool) -> Qos:
    infinite = QosTime(2147483647, 4294967295)
    return Qos(QosHistory.UNKNOWN, 0, QosReliability.RELIABLE,
               QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE, infinite, infinite,
               QosLiveliness.AUTOMATIC, infinite, False)


def _timed_bag(path: Path, n: int, period_ns: int) -> list[int]:
    """A bag with ``n`` JointStates ``period_ns`` apart, a /clock and a latched /knee/phase; their log times."""
    store = get_typestore(Stores.ROS2_JAZZY)
    T = store.types
    t0 = 1_700_000_000_000_000_000
    times = [t0 + k * period_ns for k in range(n)]
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        joint = writer.add_connection(c.JOINT_STATE.name, c.JOINT_STATE.type, typestore=store,
                                      offered_qos_profiles=[_qos(False)])
        clock = writer.add_connection(c.CLOCK.name, c.CLOCK.type, typestore=store,
                                      offered_qos_profiles=[_qos(False)])
        phase = writer.add_connection(c.PHASE.name, c.PHASE.type, typestore=store,
                                      offered_qos_profiles=[_qos(True)])
        writer.write(phase, t0, store.serialize_cdr(T[c.PHASE.type]("STF"), c.PHASE.type))
        for k, ts in enumerate(times):
            stamp = T["builtin_interfaces/msg/Time"](*divmod(k * period_ns, 10**9))
            msg = T[c.JOINT_STATE.type](T["std_msgs/msg/Header"](stamp, ""), ["knee"], np.array([float(k)]),
                                        np.zeros(0), np.zeros(0))
            writer.write(joint, ts, store.serialize_cdr(msg, c.JOINT_STATE.type))
            if k % 10 == 0:
                writer.write(clock, ts, store.serialize_cdr(T[c.CLOCK.type](stamp), c.CLOCK.type))
    return times


def _play_into_subscriber(bag: Path, play_args: list[str], env: dict[str, str], expected: int,
                          topics: list[str]) -> tuple[subprocess.CompletedProcess, dict]:
    """``kneesim bag play`` into a subscriber process; the player and what the subscriber got."""
    sub = subprocess.Popen([sys.executable, "-c", SUBSCRIBER, str(expected), "30", *topics], env=env,
                           stdout=subprocess.PIPE, text=True)
    try:
        assert sub.stdout.readline().strip() == "ready"
        play = kneesim(["bag", "play", str(bag), *play_args, "--wait-for-subscribers", "20"], env)
        assert play.returncode == 0, play.stderr
        # The result line, not the process's exit: DDS teardown at exit can stall on a loaded
        # machine, and the subscriber bounds its own wait, so the line always comes.
        return play, json.loads(sub.stdout.readline())
    finally:
        sub.kill()


@pytest.mark.parametrize("rate", [2.0, 0.5])
def test_play_count_and_timing(tmp_path: Path, ros_env, rate: float) -> None:
    n, period_ns = 200, 5_000_000  # 200 Hz for 1 s of bag time
    times = _timed_bag(tmp_path / "bag", n, period_ns)
    assert info(tmp_path / "bag").topics[c.JOINT_STATE.name].count == n
    expected = 2 * n + 1  # joint states, one clock per message with --clock, the latched phase
    _, got = _play_into_subscriber(tmp_path / "bag", ["--rate", str(rate), "--clock"], ros_env, expected,
                                   [c.JOINT_STATE.name, c.CLOCK.name, c.PHASE.name])
    joint = got[c.JOINT_STATE.name]
    assert [v for _, v in joint] == list(range(n))
    # The span from the 50th to the 150th message: the receive times at the ends carry the
    # subscriber's own start-up and teardown lag on a loaded machine, the player's pacing does not.
    lo, hi = n // 4, 3 * n // 4
    span = (joint[hi][0] - joint[lo][0]) * 1e-9
    want = (times[hi] - times[lo]) * 1e-9 / rate
    assert abs(span - want) < 0.1 * want + 0.05, (span, want)
    # Each message's interval is the recorded one scaled by 1/rate (median, robust to scheduling hiccups).
    assert np.median(np.diff([t for t, _ in joint])) * 1e-9 == pytest.approx(period_ns * 1e-9 / rate, rel=0.2)
    # --clock: /clock carries the recorded times, not the bag's own /clock (which is not replayed).
    assert [v for _, v in got[c.CLOCK.name]] == times
    assert [v for _, v in got[c.PHASE.name]] == ["STF"]


def test_play_a_window_starts_in_the_latched_state(tmp_path: Path, ros_env) -> None:
    """--start-offset / --playback-duration play the log-time window [0.25 s, 0.75 s] of the bag,
    ends included, and the latched /knee/phase recorded before it is published at its start."""
    n, period_ns = 200, 5_000_000
    times = _timed_bag(tmp_path / "bag", n, period_ns)
    window = [k for k, t in enumerate(times) if 250_000_000 <= t - times[0] <= 750_000_000]
    play, got = _play_into_subscriber(
        tmp_path / "bag", ["--rate", "2", "--start-offset", "0.25", "--playback-duration", "0.5",
                           "--topics", c.JOINT_STATE.name, c.PHASE.name],
        ros_env, len(window) + 1, [c.JOINT_STATE.name, c.PHASE.name])
    assert [v for _, v in got[c.JOINT_STATE.name]] == window == list(range(50, 151))
    assert [v for _, v in got[c.PHASE.name]] == ["STF"]
    assert f"played {len(window) + 1} messages on 2 topics" in play.stdout
    assert "(bag span 0.500 s)" in play.stdout
    bad = kneesim(["bag", "play", str(tmp_path / "bag"), "--playback-duration", "0"], ros_env)
    assert bad.returncode == 2 and "duration" in bad.stderr and "Traceback" not in bad.stderr


def test_play_as_fast_as_possible(tmp_path: Path, ros_env) -> None:
    # No more than the queue depths (player 1000, subscriber 1000): nothing paces a subscriber
    # against a player at full speed, so a longer burst would overwrite samples not yet taken.
    n = 1000
    _timed_bag(tmp_path / "bag", n, 10_000_000)  # 10 s of bag time
    play, got = _play_into_subscriber(tmp_path / "bag", ["--as-fast-as-possible", "--topics",
                                                         c.JOINT_STATE.name], ros_env, n, [c.JOINT_STATE.name])
    joint = got[c.JOINT_STATE.name]
    assert [v for _, v in joint] == list(range(n))
    # 10 s of bag time: published in a fraction of it (the player's own clock), received
    # well within it (the subscriber is the slower side, more so on a loaded machine).
    played_s = float(re.search(r"messages on 1 topics in ([0-9.]+) s", play.stdout).group(1))
    assert played_s < 2.0
    assert (joint[-1][0] - joint[0][0]) * 1e-9 < 5.0
    assert f"played {n} messages on 1 topics" in play.stdout
    bad = kneesim(["bag", "play", str(tmp_path / "bag"), "--topics", "/no/such"], ros_env)
    assert bad.returncode == 2 and "no topics" in bad.stderr and "Traceback" not in bad.stderr


def test_topic_list_echo_hz(tmp_path: Path, ros_env) -> None:
    pub = subprocess.Popen([sys.executable, "-c", RATE_PUBLISHER, "200", "50", str(PUBLISH_S)], env=ros_env,
                           stdout=subprocess.PIPE, text=True)
    try:
        # On a loaded CI machine the publisher's imports alone can outlast `--wait`.
        assert pub.stdout.readline().strip() == "ready"
        listing = kneesim(["topic", "list", "--wait", "5"], ros_env)
        assert listing.returncode == 0, listing.stderr
        for topic in (c.JOINT_STATE, c.FSM_STATE, c.PHASE):
            assert f"{topic.name} [{topic.type}]" in listing.stdout.splitlines()

        echo = kneesim(["topic", "echo", c.JOINT_STATE.name, "--count", "3"], ros_env)
        assert echo.returncode == 0, echo.stderr
        assert echo.stdout.count("\n---") == 3 and echo.stdout.count("name: [knee_prosthetic]") == 3
        positions = [float(v) for v in re.findall(r"^position: \[(.*)\]$", echo.stdout, re.M)]
        assert len(positions) == 3 and np.all(np.diff(positions) >= 1)
        # transient_local: echo started after the publish still shows the last value
        latched = kneesim(["topic", "echo", c.PHASE.name, "--count", "1"], ros_env)
        assert latched.returncode == 0 and "data: STE" in latched.stdout

        for topic, rate in ((c.JOINT_STATE.name, 200.0), (c.FSM_STATE.name, 50.0)):
            out = kneesim(["topic", "hz", topic, "--window", "2", "--duration", "3"], ros_env)
            assert out.returncode == 0, out.stderr
            measured = [float(v) for v in re.findall(r"average rate: ([0-9.]+)", out.stdout)]
            assert measured and measured[-1] == pytest.approx(rate, rel=0.1), out.stdout
            low, high, std = (float(v) for v in re.findall(
                r"min: ([0-9.]+)s max: ([0-9.]+)s std dev: ([0-9.]+)s", out.stdout)[-1])
            # Loose: a loaded 2-core machine delays single samples; the mean interval is the measure.
            assert low < 1.0 / rate < high and std < 1.0 / rate
        missing = kneesim(["topic", "echo", "/no/such", "--wait", "1"], ros_env)
        assert missing.returncode == 1 and "no publisher" in missing.stderr
    finally:
        pub.kill()
        pub.wait()


def test_interval_stats() -> None:
    rng = np.random.default_rng(0)
    intervals = 0.01 + rng.normal(0.0, 0.001, 500)
    stamps = np.concatenate([[0], np.cumsum(intervals)]) * 1e9
    stats = interval_stats(stamps.astype(np.int64))
    assert stats["rate_hz"] == pytest.approx(1.0 / intervals.mean(), rel=1e-6)
    assert stats["std_s"] == pytest.approx(intervals.std(), rel=1e-3)
    assert stats["min_s"] == pytest.approx(intervals.min(), abs=1e-9)
    assert stats["max_s"] == pytest.approx(intervals.max(), abs=1e-9)
    assert interval_stats([5]) ["rate_hz"] == 0.0


def test_echo_text_is_yaml() -> None:
    store = get_typestore(Stores.ROS2_JAZZY)
    T = store.types
    pairs = [("from", "SWE"), ("to", "STF"), ("belief", "0.93"), ("note", ""), ("colon", "a: b")]
    values = [T["diagnostic_msgs/msg/KeyValue"](k, v) for k, v in pairs]
    status = T["diagnostic_msgs/msg/DiagnosticStatus"](0, c.GAIT_EVENT_STATUS, "SWE->STF", "", values)
    header = T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](3, 250), "pylon")
    msg = T["diagnostic_msgs/msg/DiagnosticArray"](header, [status, status])
    parsed = yaml.safe_load(to_yaml(msg))
    assert parsed["header"] == {"stamp": {"sec": 3, "nanosec": 250}, "frame_id": "pylon"}
    assert len(parsed["status"]) == 2 and parsed["status"][0]["message"] == "SWE->STF"
    assert [(v["key"], v["value"]) for v in parsed["status"][1]["values"]] == pairs
    layout = T["std_msgs/msg/MultiArrayLayout"]([], 0)
    array = T["std_msgs/msg/Float64MultiArray"](layout, np.array([0.5, -1.0]))
    assert yaml.safe_load(to_yaml(array))["data"] == [0.5, -1.0]


def test_play_truncated_bag_plays_what_is_readable(tmp_path: Path, ros_env) -> None:
    _timed_bag(tmp_path / "bag", 20_000, 100_000)  # several chunks
    data = (tmp_path / "bag" / "bag.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:len(data) // 2])
    readable = info(cut)
    assert not readable.complete and 0 < readable.topics[c.JOINT_STATE.name].count < 20_000
    play = kneesim(["bag", "play", str(cut), "--rate", "0", "--topics", c.JOINT_STATE.name], ros_env)
    assert play.returncode == 0 and "Traceback" not in play.stderr
    assert f"played {readable.topics[c.JOINT_STATE.name].count} messages" in play.stdout
    assert "warning: cut.mcap:" in play.stderr  # says why the bag ends


def test_topic_hz_use_sim_time_reads_the_sim_rate(tmp_path: Path, ros_env) -> None:
    """A 200 Hz (bag time) topic replayed at half speed with its /clock: 100 Hz wall, 200 Hz sim time."""
    # 24 s of bag time, 48 s at rate 0.5: at load ~9 on two cores the player's first message came 3.6 to
    # 15.5 s after its start and each `kneesim topic hz` took 7-11 s to start (measured), so both hz runs
    # end well before the bag does; each waits for the player's publisher as long as that takes.
    n, period_ns = 4800, 5_000_000
    _timed_bag(tmp_path / "bag", n, period_ns)  # its /clock: sim time, every 10th sample
    env = {**ros_env, "PYTHONUNBUFFERED": "1"}
    player = subprocess.Popen([sys.executable, "-m", "kneesim.cli", "bag", "play", str(tmp_path / "bag"),
                               "--rate", "0.5", "--topics", c.JOINT_STATE.name, c.CLOCK.name], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        rates = {}
        for flags in ([], ["--use-sim-time"]):
            out = kneesim(["topic", "hz", c.JOINT_STATE.name, "--window", "2", "--duration", "4",
                           "--wait", "30", *flags], env)
            assert out.returncode == 0, out.stderr
            measured = [float(v) for v in re.findall(r"average rate: ([0-9.]+)", out.stdout)]
            assert measured, out.stdout
            rates[bool(flags)] = measured[-1]
        assert rates[False] == pytest.approx(100.0, rel=0.15), rates
        # /clock steps 50 ms of sim time here, so the window's ends are quantised: 10 % is ample.
        assert rates[True] == pytest.approx(200.0, rel=0.1), rates
    finally:
        player.kill()
        player.wait()


def test_bag_info_size_and_a_closed_pipe(tmp_path: Path) -> None:
    _timed_bag(tmp_path / "bag", 2000, 1_000_000)
    out = kneesim(["bag", "info", str(tmp_path / "bag")], {**os.environ})
    size = (tmp_path / "bag" / "bag.mcap").stat().st_size
    assert out.returncode == 0 and f"bag size:  {size / 2**10:.2f} KiB" in out.stdout
    # The reader is gone before kneesim writes (it is still importing): EPIPE on the first write.
    proc = subprocess.Popen([sys.executable, "-m", "kneesim.cli", "bag", "info", str(tmp_path / "bag")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    proc.stdout.close()
    stderr = proc.stderr.read()
    assert proc.wait(timeout=60) == 141
    assert "Traceback" not in stderr and "BrokenPipeError" not in stderr, stderr
