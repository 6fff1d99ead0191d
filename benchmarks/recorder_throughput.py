"""Throughput of the recorder node: messages/s and MB/s it records without loss.

A publisher process offers messages of a given size at a given rate for a few
seconds (pre-serialised, so the publisher is not the bottleneck); the recorder
runs as its own process, as in the graph. Each row reports the offered rate,
what the bag holds (count, rate over the receive span, MB/s) and the loss.
The first row is the writer alone in process (no DDS), the ceiling of the
bag format code.

Run: ``python benchmarks/recorder_throughput.py [--seconds 3]``.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

from kneesim.ros_tools.bag import info, read_raw

GRAPH_RATE_HZ = 8000.0

PUBLISHER = textwrap.dedent("""
    import json, sys, time, rclpy
    from rclpy.duration import Duration
    from rclpy.qos import QoSProfile
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64MultiArray
    from sensor_msgs.msg import JointState
    size, rate, seconds = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
    rclpy.init()
    node = rclpy.create_node("bench_publisher")
    if size == 0:
        msg = JointState(name=["knee_prosthetic"], position=[0.1], velocity=[0.2], effort=[3.0])
        cls = JointState
    else:
        cls, msg = Float64MultiArray, Float64MultiArray(data=[0.5] * (size // 8))
    pub = node.create_publisher(cls, "/bench", QoSProfile(depth=1000))
    data = serialize_message(msg)
    while pub.get_subscription_count() == 0:
        time.sleep(0.02)
    time.sleep(0.5)
    print("start", flush=True)
    n, t0 = 0, time.monotonic()
    while time.monotonic() - t0 < seconds:
        pub.publish(data)
        n += 1
        if rate > 0:
            wait = t0 + n / rate - time.monotonic()
            if wait > 0:
                time.sleep(wait)
    elapsed = time.monotonic() - t0
    pub.wait_for_all_acked(Duration(seconds=10))
    print(json.dumps({"n": n, "bytes": len(data), "elapsed": elapsed}), flush=True)
""")


def writer_alone(size: int, n: int, folder: Path) -> tuple[float, float]:
    """Messages/s and MB/s of the rosbags MCAP writer alone, with our chunk flush every 1000 messages."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    data = bytes(size)
    start = time.perf_counter()
    with Writer(folder / "alone", version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection("/bench", "std_msgs/msg/Float64MultiArray", typestore=store)
        for k in range(n):
            writer.write(conn, k, data)
            if k % 1000 == 999:
                writer.storage.close_chunk()
                writer.storage.bio.flush()
    elapsed = time.perf_counter() - start
    return n / elapsed, n * size / elapsed / 1e6


def cpu_seconds(pid: int) -> float:
    """User + system CPU time [s] a process has used so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def recorded(size: int, rate: float, seconds: float, folder: Path, env: dict[str, str],
             batch_period: float | None = None) -> dict[str, float]:
    bag = folder / f"bag_{size}_{int(rate)}_{batch_period}"
    extra = [] if batch_period is None else ["--batch-period", str(batch_period)]
    recorder = subprocess.Popen([sys.executable, "-m", "kneesim.ros_tools.recorder_node", "-o", str(bag),
                                 "--topics", "/bench", "--discovery-period", "0.2", *extra], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        publisher = subprocess.Popen([sys.executable, "-c", PUBLISHER, str(size), str(rate), str(seconds)],
                                     env=env, stdout=subprocess.PIPE, text=True)
        assert publisher.stdout.readline().strip() == "start"
        cpu_start = cpu_seconds(recorder.pid)
        out, _ = publisher.communicate(timeout=seconds + 60)
        cpu = cpu_seconds(recorder.pid) - cpu_start
        assert publisher.returncode == 0
        sent = json.loads(out)
        time.sleep(0.5)
    finally:
        recorder.send_signal(signal.SIGTERM)
        recorder.wait(timeout=30)
    summary = info(bag)
    stamps = [m.log_time_ns for m in read_raw(bag, ["/bench"])]
    count = len(stamps)
    span = (stamps[-1] - stamps[0]) * 1e-9 if count > 1 else float("nan")
    return {"offered_hz": sent["n"] / sent["elapsed"], "sent": sent["n"], "recorded": count,
            "rate_hz": (count - 1) / span, "mb_s": count * sent["bytes"] / span / 1e6,
            "loss": 1 - count / sent["n"], "bytes": sent["bytes"], "complete": summary.complete,
            "cpu_us_per_msg": 1e6 * cpu / sent["n"], "cpu_share": cpu / sent["elapsed"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="publishing time per row [s]")
    parser.add_argument("--domain-id", type=int, default=97)
    args = parser.parse_args()
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    cases = [(0, 1000.0), (0, 5000.0), (0, 10000.0), (0, 0.0), (1024, 5000.0), (1024, 0.0), (65536, 1000.0),
             (65536, 0.0)]
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for size in (128, 65536):
            msgs, mb = writer_alone(size, 50_000 if size < 1024 else 5_000, folder / str(size))
            print(f"writer alone, {size:6d} B messages: {msgs:9.0f} msg/s {mb:8.1f} MB/s")
        header = (f"{'payload B':>9} {'offered/s':>10} {'sent':>7} {'recorded':>8} {'rec msg/s':>9} "
                  f"{'MB/s':>7} {'loss %':>7} {'CPU us/msg':>10} {'CPU %':>6}")
        print(header)
        for size, rate in cases:
            print_row(recorded(size, rate, args.seconds, folder, env))
        # The graph's load: ~8 topics at 1 kHz. Both runs in this process, so the ratio holds.
        print(f"batched take (default) against one take per message, {GRAPH_RATE_HZ:.0f} msg/s:")
        print(header)
        rows = {}
        for period in (None, 0.0):
            rows[period] = recorded(0, GRAPH_RATE_HZ, args.seconds, folder, env, batch_period=period)
            print_row(rows[period])
        print(f"CPU per message, batched / per message: "
              f"{rows[None]['cpu_us_per_msg'] / rows[0.0]['cpu_us_per_msg']:.2f}")


def print_row(row: dict[str, float]) -> None:
    print(f"{row['bytes']:9d} {row['offered_hz']:10.0f} {row['sent']:7d} {row['recorded']:8d} "
          f"{row['rate_hz']:9.0f} {row['mb_s']:7.2f} {100 * row['loss']:7.2f} {row['cpu_us_per_msg']:10.1f} "
          f"{100 * row['cpu_share']:6.1f}" + ("" if row["complete"] else "  (bag not complete!)"), flush=True)


if __name__ == "__main__":
    main()
