"""The recorder node, measured with real processes over Fast DDS (issue 5 test 2, issue 8 test 3).

A publisher process sends numbered messages on contract topics of several
types, a latched topic's publisher is started before the recorder, and the
recorder runs as its own process. The bag is then read back with ``rosbags``
(the complete case) and with our truncated-bag aware reader (the SIGKILL case).
"""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from kneesim.ros_tools.bag import BagError, format_info, format_size, info, read_messages, read_raw
from kneesim_core.codecs import decode_fsm_state, decode_status
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from kneesim_core import contract as c

FLUSH_S = 0.2
_domains = itertools.count()

# Publishes n numbered samples on four contract topics at `rate` Hz once the
# recorder is matched on all of them; the sequence number k is in every message.
PUBLISHER = textwrap.dedent("""
    import json, sys, time, rclpy
    from kneesim_core import contract as c
    from rclpy.duration import Duration
    n, rate = int(sys.argv[1]), float(sys.argv[2])
    rclpy.init()
    node = rclpy.create_node("test_publisher")
    topics = [c.JOINT_STATE, c.PYLON_WRENCH, c.FSM_STATE, c.GAIT_EVENT]
    pubs = [node.create_publisher(c.msg_type(t.type), t.name, c.qos_profile(t.qos)) for t in topics]
    # Off-contract topics, found only by the recorder's graph polling: reliable and best_effort.
    from std_msgs.msg import Int32
    extra = [node.create_publisher(Int32, "/test/extra", 1000),
             node.create_publisher(Int32, "/test/best_effort", c.qos_profile(c.Qos(1000, reliable=False)))]
    pubs += extra
    end = time.monotonic() + 30
    while any(p.get_subscription_count() == 0 for p in pubs):
        if time.monotonic() > end:
            sys.exit("no subscriber")
        time.sleep(0.05)
    JS, WS, FA, DA = (c.msg_type(t.type) for t in topics)
    from diagnostic_msgs.msg import DiagnosticStatus
    counts = dict.fromkeys((t.name for t in topics), 0)
    counts["/test/extra"] = counts["/test/best_effort"] = n
    t0 = time.monotonic()
    for k in range(n):
        stamp = c.stamp_of(k * 0.001)
        js = JS(name=[c.JOINT_NAME], position=[float(k)], velocity=[0.0], effort=[0.0])
        js.header.stamp.sec, js.header.stamp.nanosec = stamp
        ws = WS()
        ws.header.stamp, ws.header.frame_id, ws.wrench.force.z = js.header.stamp, c.WRENCH_FRAME, float(k)
        fa = FA(data=[k * 0.001, 0.1, 0.0, 700.0, 1.0, 0.0])
        for pub, msg in zip(pubs, (js, ws, fa)):
            pub.publish(msg)
        counts[c.JOINT_STATE.name] += 1; counts[c.PYLON_WRENCH.name] += 1; counts[c.FSM_STATE.name] += 1
        if k % 10 == 0:
            da = DA(status=[DiagnosticStatus(name=c.GAIT_EVENT_STATUS, message=str(k))])
            da.header.stamp = js.header.stamp
            pubs[3].publish(da)
            counts[c.GAIT_EVENT.name] += 1
        for pub in extra:
            pub.publish(Int32(data=k))
        wait = t0 + (k + 1) / rate - time.monotonic()
        if wait > 0:
            time.sleep(wait)
    for p in pubs:
        p.wait_for_all_acked(Duration(seconds=10))
    print(json.dumps(counts), flush=True)
""")

# The latched phase topic, published once and held until the process is killed.
LATCHED = textwrap.dedent("""
    import time, rclpy
    from kneesim_core import contract as c
    rclpy.init()
    node = rclpy.create_node("test_latched")
    pub = node.create_publisher(c.msg_type(c.PHASE.type), c.PHASE.name, c.qos_profile(c.PHASE.qos))
    pub.publish(c.msg_type(c.PHASE.type)(data="SWE"))
    other = node.create_publisher(c.msg_type(c.PHASE.type), "/test/latched", c.qos_profile(c.PHASE.qos))
    other.publish(c.msg_type(c.PHASE.type)(data="off-contract"))
    print("latched", flush=True)
    while rclpy.ok():
        time.sleep(0.1)
""")


@pytest.fixture
def ros_env() -> dict[str, str]:
    """Environment of one test's processes: its own domain id, discovery on this host."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(1 + (os.getpid() * 3 + next(_domains)) % 100)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return env


@pytest.fixture
def procs():
    """Start processes (stdout to a file); every one left is killed at teardown."""
    started: list[subprocess.Popen] = []

    def start(args: list[str], env: dict[str, str], log: Path) -> subprocess.Popen:
        proc = subprocess.Popen(args, env=env, stdout=log.open("w"), stderr=subprocess.STDOUT, text=True)
        started.append(proc)
        return proc

    yield start
    for proc in started:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def wait_for_text(log: Path, text: str, proc: subprocess.Popen, timeout: float = 30.0) -> None:
    end = time.monotonic() + timeout
    while text not in log.read_text():
        assert proc.poll() is None, f"process ended early:\n{log.read_text()}"
        assert time.monotonic() < end, f"{text!r} not seen in {timeout} s:\n{log.read_text()}"
        time.sleep(0.05)


def recorder_args(bag: Path) -> list[str]:
    return [sys.executable, "-m", "kneesim.ros_tools.recorder_node", "-o", str(bag),
            "--flush-interval", str(FLUSH_S), "--discovery-period", "0.2"]


def seq_of(topic: str, msg) -> int:
    """The publisher's sequence number, read back from the message content."""
    if topic == c.JOINT_STATE.name:
        return int(msg.position[0])
    if topic == c.PYLON_WRENCH.name:
        return int(msg.wrench.force.z)
    if topic == c.FSM_STATE.name:
        return round(decode_fsm_state(msg).t * 1000)
    if topic == "/test/extra":
        return msg.data
    return int(decode_status(msg).message)


def test_sigterm_bag_is_complete(tmp_path: Path, ros_env, procs) -> None:
    n = 600
    latched = procs([sys.executable, "-c", LATCHED], ros_env, tmp_path / "latched.log")
    wait_for_text(tmp_path / "latched.log", "latched", latched)
    bag = tmp_path / "bag"
    recorder = procs(recorder_args(bag), ros_env, tmp_path / "recorder.log")
    wait_for_text(tmp_path / "recorder.log", "recording to", recorder)
    publisher = subprocess.run([sys.executable, "-c", PUBLISHER, str(n), "500"], env=ros_env,
                               capture_output=True, text=True, timeout=120)
    assert publisher.returncode == 0, publisher.stderr
    sent = json.loads(publisher.stdout)
    recorder.send_signal(signal.SIGTERM)
    assert recorder.wait(timeout=30) == 0, (tmp_path / "recorder.log").read_text()
    log = (tmp_path / "recorder.log").read_text()
    assert f"{c.JOINT_STATE.name}: {n}" in log  # the counts logged at shutdown
    # The size it reports is the file's, as bag info gives it.
    size = (bag / f"{bag.name}.mcap").stat().st_size
    assert f"messages, {format_size(size)} on" in log
    assert f"bag size:  {format_size(size)}" in format_info(info(bag))
    assert "incompatible" not in log and "not recording" not in log

    # rosbags reads it through metadata.yaml and the MCAP summary.
    with Reader(bag) as reader:
        counts = {conn.topic: conn.msgcount for conn in reader.connections}
        types = {conn.topic: conn.msgtype for conn in reader.connections}
        # message definitions stored, as ros2 bag play and Foxglove need them
        assert all(conn.msgdef.data for conn in reader.connections)
        assert reader.message_count == sum(counts.values())
    best_effort = sent.pop("/test/best_effort")
    # best_effort may drop under load; recorded at all means the subscription matched its QoS
    assert 0.9 * best_effort <= counts["/test/best_effort"] <= best_effort
    for topic, count in sent.items():
        assert counts[topic] == count, topic
        assert types[topic] == next((t.type for t in c.TOPICS if t.name == topic), "std_msgs/msg/Int32")
    assert counts[c.PHASE.name] == 1 and types[c.PHASE.name] == c.PHASE.type
    assert counts["/test/latched"] == 1  # found by polling, latched: transient_local taken from the publisher

    # Sequence numbers: every sample, once, in order.
    seqs: dict[str, list[int]] = {}
    for topic, _, msg in read_messages(bag, list(sent) + [c.PHASE.name, "/test/latched"]):
        if topic == c.PHASE.name:
            assert msg.data == "SWE"
        elif topic == "/test/latched":
            assert msg.data == "off-contract"
        else:
            seqs.setdefault(topic, []).append(seq_of(topic, msg))
    for topic in (c.JOINT_STATE.name, c.PYLON_WRENCH.name, c.FSM_STATE.name, "/test/extra"):
        assert seqs[topic] == list(range(n)), topic
    assert seqs[c.GAIT_EVENT.name] == list(range(0, n, 10))

    # The recorder's own health on /diagnostics (recorded with the rest): its written count grows.
    statuses = [decode_status(msg) for _, _, msg in read_messages(bag, [c.DIAGNOSTICS.name])]
    health = [status.values for status in statuses if status.name == "recorder"]
    assert health, "no /diagnostics from the recorder"
    written = [int(h["messages_written"]) for h in health]
    assert written == sorted(written) and health[-1]["bag"] == str(bag)
    assert len(c.TOPICS) <= int(health[-1]["topics"]) <= len(counts)  # the contract's at once, then found

    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["message_count"] == sum(counts.values())
    latched_qos = next(t for t in meta["topics_with_message_count"]
                       if t["topic_metadata"]["name"] == c.PHASE.name)
    assert latched_qos["topic_metadata"]["offered_qos_profiles"][0]["durability"] == "transient_local"
    summary = info(bag)
    assert summary.complete and not summary.problems
    assert summary.topics[c.JOINT_STATE.name].count == n
    # The MCAP reference reader (what Foxglove and rosbag2's MCAP plugin follow) agrees.
    with (bag / f"{bag.name}.mcap").open("rb") as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == "ros2"
        mcap_summary = reader.get_summary()
        assert mcap_summary.statistics.message_count == meta["message_count"]
        for channel in mcap_summary.channels.values():
            schema = mcap_summary.schemas[channel.schema_id]
            assert channel.message_encoding == "cdr" and schema.encoding == "ros2msg" and schema.data
        assert sum(1 for _ in reader.iter_messages()) == meta["message_count"]


def test_sigkill_bag_readable_to_last_flushed_chunk(tmp_path: Path, ros_env, procs) -> None:
    bag = tmp_path / "bag"
    recorder = procs(recorder_args(bag), ros_env, tmp_path / "recorder.log")
    wait_for_text(tmp_path / "recorder.log", "recording to", recorder)
    # 20 s worth at 500 Hz: still publishing when the recorder is killed.
    publisher = procs([sys.executable, "-c", PUBLISHER, "10000", "500"], ros_env, tmp_path / "publisher.log")
    end = time.monotonic() + 30
    while not any(bag.glob("*.mcap")) or next(bag.glob("*.mcap")).stat().st_size < 50_000:
        assert time.monotonic() < end and publisher.poll() is None, (tmp_path / "publisher.log").read_text()
        time.sleep(0.05)
    time.sleep(1.0)
    recorder.send_signal(signal.SIGKILL)
    killed_ns = time.time_ns()
    recorder.wait(timeout=10)
    publisher.kill()

    assert not (bag / "metadata.yaml").exists()
    summary = info(bag)
    assert not summary.complete
    assert any("metadata.yaml is missing" in p for p in summary.problems)
    problems: list[str] = []
    joint = [(ts, seq_of(topic, msg)) for topic, ts, msg in read_messages(bag, [c.JOINT_STATE.name], problems)]
    assert problems  # the reader says why the bag ends
    seqs = [s for _, s in joint]
    assert len(seqs) > 100 and seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # no gap up to the cut
    assert summary.topics[c.JOINT_STATE.name].count == len(seqs)
    # Loss bounded by the flush interval: the last readable message was received at most
    # one flush period (plus scheduling slack on a loaded machine) before the kill.
    lost_s = (killed_ns - joint[-1][0]) * 1e-9
    print(f"SIGKILL: {len(seqs)} joint states readable, last received {lost_s:.3f} s before the kill")
    assert 0 <= lost_s < FLUSH_S + 0.5, lost_s

    cli = subprocess.run([sys.executable, "-m", "kneesim.cli", "bag", "info", str(bag)],
                         capture_output=True, text=True, timeout=60)
    assert cli.returncode == 1
    assert "TRUNCATED" in cli.stdout and "Traceback" not in cli.stderr
    assert f"{summary.message_count} messages readable" in cli.stdout

    # kneesim bag recover: summary and metadata.yaml rewritten; mcap's indexed reader (0 messages
    # before: no summary) and rosbags (which refused the bag) read every message that reached the disk.
    cli = subprocess.run([sys.executable, "-m", "kneesim.cli", "bag", "recover", str(bag)],
                         capture_output=True, text=True, timeout=120)
    assert cli.returncode == 0, cli.stdout + cli.stderr
    assert f"rewrote {summary.message_count} messages" in cli.stdout
    recovered = info(bag)
    assert recovered.complete and recovered.message_count == summary.message_count
    with (bag / f"{bag.name}.mcap").open("rb") as stream:
        assert sum(1 for _ in make_reader(stream).iter_messages()) == summary.message_count
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag) as reader:
        assert reader.message_count == summary.message_count
        joint_after = [seq_of(conn.topic, store.deserialize_cdr(raw, conn.msgtype))
                       for conn, _, raw in reader.messages() if conn.topic == c.JOINT_STATE.name]
    assert joint_after == seqs
    assert (bag / f"{bag.name}.mcap.truncated").exists()  # the original, kept


def _offline_bag(path: Path, chunks: int, per_chunk: int) -> list[int]:
    """A bag of numbered JointStates written in process, ``per_chunk`` to a chunk; the chunk start offsets."""
    store = get_typestore(Stores.ROS2_JAZZY)
    JointState = store.types["sensor_msgs/msg/JointState"]
    Header, Time = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    starts = []
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection(c.JOINT_STATE.name, c.JOINT_STATE.type, typestore=store)
        for k in range(chunks * per_chunk):
            msg = JointState(Header(Time(0, k), ""), ["knee"], np.array([float(k)]), np.zeros(1), np.zeros(1))
            writer.write(conn, 1_000_000 * (k + 1), store.serialize_cdr(msg, c.JOINT_STATE.type))
            if (k + 1) % per_chunk == 0:
                writer.storage.bio.flush()
                starts.append(writer.storage.bio.tell())
                writer.storage.close_chunk()
    return starts


def test_truncated_and_corrupt_files(tmp_path: Path) -> None:
    per_chunk = 100
    starts = _offline_bag(tmp_path / "full", 5, per_chunk)
    data = (tmp_path / "full" / "full.mcap").read_bytes()
    assert info(tmp_path / "full").complete
    # Cut exactly at a chunk start (all earlier chunks whole) and in the middle of a chunk.
    for i, start in enumerate(starts):
        for cut, readable in ((start, i * per_chunk), (start + 500, i * per_chunk)):
            target = tmp_path / f"cut_{i}_{cut}.mcap"
            target.write_bytes(data[:cut])
            problems: list[str] = []
            seqs = [int(m.position[0]) for _, _, m in read_messages(target, problems=problems)]
            assert seqs == list(range(readable)), (i, cut)
            assert problems and not info(target).complete

    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(os.urandom(4096))
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    for bad in (garbage, empty, tmp_path / "missing"):
        with pytest.raises(BagError, match="not an MCAP file|no such bag"):
            info(bad)
        cli = subprocess.run([sys.executable, "-m", "kneesim.cli", "bag", "info", str(bad)],
                             capture_output=True, text=True, timeout=60)
        assert cli.returncode == 2 and "Traceback" not in cli.stderr and str(bad) in cli.stderr

    # A damaged length field inside the file: the chunks before it are read, the damage is named.
    damaged = bytearray(data)
    damaged[starts[2] + 1:starts[2] + 9] = (2**40).to_bytes(8, "little")
    (tmp_path / "damaged.mcap").write_bytes(bytes(damaged))
    summary = info(tmp_path / "damaged.mcap")
    assert summary.message_count == 2 * per_chunk and not summary.complete
    assert any("needs" in p for p in summary.problems)
    damaged = bytearray(data)
    damaged[starts[1] + 50:starts[1] + 58] = (2**40).to_bytes(8, "little")  # a record inside the chunk
    (tmp_path / "damaged2.mcap").write_bytes(bytes(damaged))
    summary = info(tmp_path / "damaged2.mcap")
    assert summary.message_count == per_chunk and any("corrupt" in p for p in summary.problems)
    assert sum(1 for _ in read_raw(tmp_path / "damaged2.mcap")) == per_chunk


@pytest.mark.parametrize("flag, value", [("--flush-interval", "0"), ("--batch-period", "-0.1"),
                                         ("--batch-period", "nan")])
def test_bad_options_are_refused_by_name(tmp_path: Path, flag: str, value: str) -> None:
    argv = [sys.executable, "-m", "kneesim.ros_tools.recorder_node", "-o", str(tmp_path / "bag"), flag, value]
    cli = subprocess.run(argv, capture_output=True, text=True, timeout=60)
    assert cli.returncode == 2 and flag in cli.stderr and "Traceback" not in cli.stderr, cli.stderr
    assert not (tmp_path / "bag").exists()  # nothing created for a refused start


# Joint states stamped 1, 2, 3, 1, 4 ms (a restart or a forged sample: the fourth goes back).
BACKWARDS = textwrap.dedent("""
    import sys, time, rclpy
    from kneesim_core import contract as c
    from rclpy.duration import Duration
    rclpy.init()
    node = rclpy.create_node("test_backwards")
    JS = c.msg_type(c.JOINT_STATE.type)
    pub = node.create_publisher(JS, c.JOINT_STATE.name, c.qos_profile(c.JOINT_STATE.qos))
    end = time.monotonic() + 30
    while pub.get_subscription_count() == 0:
        if time.monotonic() > end:
            sys.exit("no subscriber")
        time.sleep(0.05)
    time.sleep(0.5)
    for k in (1, 2, 3, 1, 4):
        msg = JS(name=[c.JOINT_NAME], position=[float(k)], velocity=[0.0], effort=[0.0])
        msg.header.stamp.sec, msg.header.stamp.nanosec = c.stamp_of(k * 1e-3)
        pub.publish(msg)
    pub.wait_for_all_acked(Duration(seconds=10))
    print("sent", flush=True)
""")


def test_stamps_going_backwards_are_recorded_and_marked(tmp_path: Path, ros_env, procs) -> None:
    bag = tmp_path / "bag"
    recorder = procs(recorder_args(bag), ros_env, tmp_path / "recorder.log")
    wait_for_text(tmp_path / "recorder.log", "recording to", recorder)
    publisher = procs([sys.executable, "-c", BACKWARDS], ros_env, tmp_path / "publisher.log")
    assert publisher.wait(timeout=60) == 0, (tmp_path / "publisher.log").read_text()
    time.sleep(0.5)
    recorder.send_signal(signal.SIGINT)
    assert recorder.wait(timeout=30) == 0
    joint = [int(m.position[0]) for _, _, m in read_messages(bag, [c.JOINT_STATE.name])]
    assert joint == [1, 2, 3, 1, 4]  # recorded as received
    marks = [decode_status(m) for _, _, m in read_messages(bag, ["/recorder/stamp_backwards"])]
    assert len(marks) == 1
    values = marks[0].values
    assert values["topic"] == c.JOINT_STATE.name
    assert (int(values["stamp_ns"]), int(values["previous_ns"])) == (1_000_000, 3_000_000)


def test_a_restarted_recorder_records_into_the_next_part(tmp_path: Path, ros_env, procs) -> None:
    """The recorder SIGKILLed and started again with the same command line (kneesim launch --restart)."""
    bag = tmp_path / "bag"
    first = procs(recorder_args(bag), ros_env, tmp_path / "first.log")
    wait_for_text(tmp_path / "first.log", "recording to", first)
    publisher = procs([sys.executable, "-c", PUBLISHER, "6000", "500"], ros_env, tmp_path / "publisher.log")
    end = time.monotonic() + 30
    while not any(bag.glob("*.mcap")) or next(bag.glob("*.mcap")).stat().st_size < 20_000:
        assert time.monotonic() < end and publisher.poll() is None, (tmp_path / "publisher.log").read_text()
        time.sleep(0.05)
    first.send_signal(signal.SIGKILL)
    first.wait(timeout=10)
    second = procs(recorder_args(bag), ros_env, tmp_path / "second.log")
    wait_for_text(tmp_path / "second.log", "recording to", second)
    # The publisher's own worst case: 12 s of publishing, then up to 10 s per reliable publisher
    # for acks, which a SIGKILLed reader holds back until its DDS lease runs out.
    assert publisher.wait(timeout=120) == 0
    time.sleep(0.5)
    second.send_signal(signal.SIGINT)
    assert second.wait(timeout=30) == 0
    log = (tmp_path / "second.log").read_text()
    assert f"{bag} is the bag of a recorder that did not finish; recording the rest into {bag}_part2" in log
    part2 = tmp_path / "bag_part2"
    assert info(part2).complete and not info(bag).complete  # the first one is left for bag recover
    before = [seq_of(t, m) for t, _, m in read_messages(bag, [c.JOINT_STATE.name])]
    after = [seq_of(t, m) for t, _, m in read_messages(part2, [c.JOINT_STATE.name])]
    assert before and after and after[-1] == 5999 and before[-1] < after[0]
