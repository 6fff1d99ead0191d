"""The recorder node: every topic of the graph into a rosbag2 MCAP bag.

Topics are discovered from the ROS graph (re-polled every
``discovery_period_s``, so late publishers are picked up) and subscribed raw:
the CDR bytes go into the bag without being deserialised. Each subscription
takes the QoS its publishers offer (transient_local where all of them offer
it, so latched topics are caught; best_effort where any of them is), with a
deep keep-last queue so bursts are not overwritten before they are taken.

Durability: messages collect in a bounded in-memory buffer; every
``flush_interval_s`` (or when it holds ``max_chunk_bytes``) the buffer is
written, sorted by receive time, as one closed MCAP chunk and handed to the
operating system. MCAP chunks are self-contained,
so a recorder killed with SIGKILL leaves a bag readable up to its last flushed
chunk (``kneesim bag info`` reports it as truncated); the loss is bounded by
the flush interval. SIGINT and SIGTERM close the bag properly: last chunk,
MCAP summary and ``metadata.yaml``. ``kneesim bag recover BAG`` rewrites a
killed recorder's bag with its summary and ``metadata.yaml``. A recorder
started on the ``--output`` of one that was killed (``kneesim launch --restart
recorder`` restarts it with the same command line) leaves that bag as it is and
records the rest of the experiment into ``BAG_part2`` (then ``_part3``, ...).

Sample time going backwards on a per-sample topic (a plant restart, a forged or replayed
message) is recorded as received and marked: each such message adds a
``/recorder/stamp_backwards`` DiagnosticArray to the bag (written by the
recorder, not published) naming the topic, the stamp and the one before, and
is counted on ``/diagnostics``.

Bags are written by ``rosbags`` (rosbag2 format 9, MCAP storage, message
definitions and type hashes from its ROS 2 Jazzy typestore), which is what
``ros2 bag play`` and Foxglove open.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import struct
import sys
import time
from functools import partial
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from kneesim_core.codecs import encode_status
from kneesim_core.contract import DISCOVERY_RANGE, RECORDER_NODE, TOPICS, msg_type, qos_profile
from kneesim_core.node_support import Diagnostics
from rclpy.clock import Clock, ClockType
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rclpy.signals import SignalHandlerOptions
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.typesys import Stores, get_typestore

from kneesim.ros_tools.bag import bag_size, format_size

_INFINITE_NS = 2**63 - 1
STAMP_BACKWARDS = "/recorder/stamp_backwards"  # the recorder's marks in the bag (not published)
# Whose stamps are checked: the per-sample topics, one publisher each and stamped with the sample
# time (on /diagnostics or /knee/fault several nodes' clocks interleave).
_SAMPLE_TOPICS = frozenset(topic.name for topic in TOPICS if topic.rate == "sample")
_STAMP = {1: struct.Struct("<iI"), 0: struct.Struct(">iI")}  # header.stamp after the CDR encapsulation
_DRAIN_BATCH = 64  # messages taken per topic and pass of Recorder.drain


def default_bag_path(root: str | Path = "bags") -> Path:
    """A new timestamped bag directory under ``root`` (``kneesim_YYYY_MM_DD-HH_MM_SS``)."""
    root = Path(root)
    base = root / time.strftime("kneesim_%Y_%m_%d-%H_%M_%S")
    path, n = base, 1
    while path.exists():
        path, n = Path(f"{base}_{n}"), n + 1
    return path


def _killed_bag(path: Path) -> bool:
    """True if ``path`` is the bag directory of a recorder that did not close it (no metadata.yaml)."""
    return path.is_dir() and not (path / "metadata.yaml").exists() and any(path.glob("*.mcap"))


def next_part(path: Path) -> Path:
    """The first ``<path>_part<N>`` (N = 2, 3, ...) that does not exist: where a restarted recorder records."""
    n = 2
    while (candidate := path.with_name(f"{path.name}_part{n}")).exists():
        n += 1
    return candidate


def _qos_time(duration: Any) -> QosTime:
    ns = duration.nanoseconds
    if ns >= _INFINITE_NS:  # rosbag2 writes "infinite" as the largest rmw_time_t
        return QosTime(2147483647, 4294967295)
    return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)


def offered_qos(profile: QoSProfile) -> Qos:
    """A publisher's discovered QoS profile in the form rosbag2 stores in ``offered_qos_profiles``."""
    def member(enum: Any, policy: Any) -> Any:
        return enum.__members__.get(policy.name, enum.UNKNOWN)

    return Qos(member(QosHistory, profile.history), profile.depth,
               member(QosReliability, profile.reliability), member(QosDurability, profile.durability),
               _qos_time(profile.deadline), _qos_time(profile.lifespan),
               member(QosLiveliness, profile.liveliness), _qos_time(profile.liveliness_lease_duration),
               profile.avoid_ros_namespace_conventions)


def subscription_qos(offered: list[QoSProfile], depth: int) -> QoSProfile:
    """A subscription QoS compatible with every offered profile.

    transient_local only if every publisher offers it (a transient_local reader
    does not match a volatile writer), reliable unless some publisher is
    best_effort (a reliable reader does not match a best_effort writer).
    """
    latched = bool(offered) and all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
    reliable = all(p.reliability != ReliabilityPolicy.BEST_EFFORT for p in offered)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class Recorder(Node):
    """Records the graph's topics into ``bag_path``.

    Parameters
    ----------
    bag_path : Path
        Bag directory to create (must not exist).
    topics : list of str, optional
        Record only these topics (default: every topic). Contract topics are
        subscribed at once, others once discovery sees a publisher.
    exclude : str, optional
        Regular expression of topic names not to record.
    flush_interval_s : float
        Period [s] of writing the buffered messages as a closed chunk handed to
        the OS: the most a SIGKILL loses.
    max_chunk_bytes : int
        Flush earlier when the buffer holds this many message bytes (bounds memory).
    discovery_period_s : float
        Period [s] of re-reading the graph for new topics.
    queue_depth : int
        Keep-last depth of each subscription.
    diagnostics_period_s : float
        Period [s of wall time] of the recorder's status on ``/diagnostics`` (messages
        written and their rate, bytes, chunks, what is buffered; WARN while a publisher's
        QoS keeps its messages out of the bag).
    """

    def __init__(self, bag_path: Path, topics: list[str] | None = None, exclude: str | None = None,
                 flush_interval_s: float = 0.5, max_chunk_bytes: int = 1 << 20,
                 discovery_period_s: float = 1.0, queue_depth: int = 10000,
                 diagnostics_period_s: float = 1.0) -> None:
        super().__init__(RECORDER_NODE)
        if min(flush_interval_s, discovery_period_s, max_chunk_bytes, queue_depth, diagnostics_period_s) <= 0:
            raise ValueError("flush_interval_s, discovery_period_s, max_chunk_bytes, queue_depth and "
                             "diagnostics_period_s must be > 0")
        self.bag_path = Path(bag_path)
        self._wanted = None if topics is None else set(topics)
        self._exclude = re.compile(exclude) if exclude else None
        self._max_chunk_bytes = max_chunk_bytes
        self._queue_depth = queue_depth
        self._typestore = get_typestore(Stores.ROS2_JAZZY)
        self.bag_path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = Writer(self.bag_path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self.counts: dict[str, int] = {}
        self._recorded: dict[str, tuple[Any, Any]] = {}  # topic -> (bag connection, subscription)
        self._skipped: set[str] = set()
        self._warned: set[str] = set()
        self._buffer: list[tuple[int, int, bytes]] = []  # (receive time ns, connection id, CDR)
        self._buffer_bytes = 0
        self._connections: dict[int, Any] = {}
        self._last_stamp: dict[int, int] = {}  # connection id of a stamped topic -> its last stamp [ns]
        self._marks = None  # the bag connection of STAMP_BACKWARDS, once there is a mark
        self.stamps_backwards: dict[str, int] = {}
        self.bytes_written = 0
        self.chunks_flushed = 0
        # The contract's topics are subscribed at once, with the QoS their publishers
        # are bound to: nothing of the graph is missed while discovery catches up.
        for topic in TOPICS:
            if self._selected(topic.name):
                self._record(topic.name, topic.type, [qos_profile(topic.qos)])
        self._discover()
        # Steady-clock timers: with use_sim_time the node's clock stands still until /clock
        # starts and after it stops, and the recorder must discover and flush meanwhile.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(discovery_period_s, self._discover, clock=steady)
        self.create_timer(flush_interval_s, self.flush, clock=steady)
        self.diagnostics = Diagnostics(self, self._health, diagnostics_period_s)
        self.get_logger().info(f"recording to {self.bag_path} (flush every {flush_interval_s} s)")

    def _health(self) -> tuple[bytes, str, dict[str, Any]]:
        written = sum(self.counts.values())
        values = {"bag": str(self.bag_path), "topics": len(self._recorded), "messages_written": written,
                  "message_rate_hz": self.diagnostics.rate("written", written),
                  "messages_buffered": len(self._buffer), "bytes_written": self.bytes_written,
                  "chunks_flushed": self.chunks_flushed,
                  "stamps_backwards": sum(self.stamps_backwards.values())}
        if self._warned:
            return (DiagnosticStatus.WARN, "recording; not recording incompatible publishers of "
                    + ", ".join(sorted(self._warned)), values)
        return DiagnosticStatus.OK, f"recording {len(self._recorded)} topics", values

    def _selected(self, name: str) -> bool:
        return (self._wanted is None or name in self._wanted) and not (
            self._exclude is not None and self._exclude.search(name))

    def _discover(self) -> None:
        for name, types in self.get_topic_names_and_types():
            if name in self._skipped:
                continue
            if name in self._recorded:
                self._check_compatible(name)
                continue
            if not self._selected(name):
                self._skipped.add(name)
                continue
            offered = [info.qos_profile for info in self.get_publishers_info_by_topic(name)]
            if not offered:
                continue  # only subscribers so far; record it once someone publishes
            if len(types) != 1:
                self.get_logger().warning(f"not recording {name}: published with several types {types}")
                self._skipped.add(name)
                continue
            self._record(name, types[0], offered)

    def _check_compatible(self, name: str) -> None:
        """Warn once about a publisher our subscription cannot match (its messages are not recorded)."""
        if name in self._warned:
            return
        qos = self._recorded[name][1].qos_profile
        for info in self.get_publishers_info_by_topic(name):
            offered = info.qos_profile
            unreliable = (qos.reliability == ReliabilityPolicy.RELIABLE
                          and offered.reliability == ReliabilityPolicy.BEST_EFFORT)
            volatile = (qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
                        and offered.durability == DurabilityPolicy.VOLATILE)
            if unreliable or volatile:
                self.get_logger().warning(
                    f"{name}: publisher {info.node_name} offers {offered.reliability.name}/"
                    f"{offered.durability.name}, incompatible with the contract QoS the recorder "
                    "subscribed with: its messages are not recorded")
                self._warned.add(name)
                return

    def _record(self, name: str, msgtype: str, offered: list[QoSProfile]) -> None:
        """Subscribe ``name`` raw and add its bag connection; ``offered``: the publishers' QoS profiles."""
        try:
            if msgtype not in self._typestore.types:
                raise LookupError("not a ROS 2 Jazzy type known to the typestore")
            cls = msg_type(msgtype)
        except (LookupError, ImportError, AttributeError, ValueError) as error:
            self.get_logger().warning(f"not recording {name} [{msgtype}]: {error}")
            self._skipped.add(name)
            return
        connection = self._writer.add_connection(
            name, msgtype, typestore=self._typestore, offered_qos_profiles=[offered_qos(p) for p in offered])
        self.counts[name] = 0
        self._connections[connection.id] = connection
        if name in _SAMPLE_TOPICS and next(iter(cls.get_fields_and_field_types()), None) == "header":
            self._last_stamp[connection.id] = -1
        self._recorded[name] = (connection, self.create_subscription(
            cls, name, partial(self._on_message, connection), subscription_qos(offered, self._queue_depth),
            raw=True))
        self.get_logger().debug(f"recording {name} [{msgtype}]")

    def _on_message(self, connection: Any, data: bytes, info: dict[str, Any]) -> None:
        # The receive time, as rosbag2 records it; the sample time stays in the message.
        received = info["received_timestamp"]
        self._buffer.append((received, connection.id, data))
        self._buffer_bytes += len(data)
        last = self._last_stamp.get(connection.id)
        if last is not None and len(data) >= 12:
            sec, nanosec = _STAMP[data[1] & 1].unpack_from(data, 4)
            stamp = sec * 1_000_000_000 + nanosec
            if stamp < last:
                self._mark_backwards(connection.topic, stamp, last, received)
            self._last_stamp[connection.id] = stamp

    def _mark_backwards(self, topic: str, stamp: int, last: int, received: int) -> None:
        """Write a mark beside a message whose sample time is before its predecessor's on the topic."""
        self.stamps_backwards[topic] = self.stamps_backwards.get(topic, 0) + 1
        if self._marks is None:
            self._marks = self._writer.add_connection(STAMP_BACKWARDS, "diagnostic_msgs/msg/DiagnosticArray",
                                                      typestore=self._typestore)
            self._connections[self._marks.id] = self._marks
            self.counts[STAMP_BACKWARDS] = 0
        message = f"{topic}: stamp {stamp * 1e-9:.9f} s after {last * 1e-9:.9f} s"
        mark = serialize_message(encode_status(
            f"{RECORDER_NODE}/stamp_backwards", message,
            {"topic": topic, "stamp_ns": stamp, "previous_ns": last,
             "count": self.stamps_backwards[topic]}, level=DiagnosticStatus.WARN))
        self._buffer.append((received, self._marks.id, mark))
        self._buffer_bytes += len(mark)

    def drain(self) -> int:
        """Take every message waiting in the subscriptions' queues; the number taken.

        The executor costs tens of microseconds per callback; taking the queued
        messages directly in one loop is what lets the recorder keep up with
        several 1 kHz topics. Called by :func:`main` after each executor spin.
        """
        taken = 0
        while taken < self._queue_depth:
            # Passes of a few messages per topic, flushed only between passes, so that a
            # chunk covers one time window of every topic even when the recorder has a
            # backlog; the bound on passes keeps a flood from starving the flush timer.
            taken_now = 0
            for connection, subscription in self._recorded.values():
                with subscription.handle:
                    for _ in range(_DRAIN_BATCH):
                        item = subscription.handle.take_message(subscription.msg_type, True)
                        if item is None:
                            break
                        self._on_message(connection, *item)
                        taken_now += 1
            taken += taken_now
            if self._buffer_bytes >= self._max_chunk_bytes:
                self.flush()
            if taken_now == 0:
                break
        return taken

    def flush(self) -> None:
        """Write the buffered messages, in receive order, as a closed chunk and push it to the OS."""
        storage = self._writer.storage
        if storage is None:
            return
        self._buffer.sort(key=lambda item: item[0])  # drained queues interleave topics
        for stamp, cid, data in self._buffer:
            connection = self._connections[cid]
            self._writer.write(connection, stamp, data)
            self.counts[connection.topic] += 1
            self.bytes_written += len(data)
        self._buffer.clear()
        self._buffer_bytes = 0
        # rosbags (pinned 0.11.9) closes chunks only at 1 MiB; its MCAP storage's
        # close_chunk() is what makes the chunk durable now.
        if storage.chunk.msgs:
            storage.close_chunk()
            self.chunks_flushed += 1
        storage.bio.flush()

    def close(self) -> None:
        """Write the last chunk, the MCAP summary and metadata.yaml; log the counts per topic."""
        if self._writer.storage is None:
            return
        self.flush()
        self._writer.close()
        total = sum(self.counts.values())
        lines = [f"  {name}: {count}" for name, count in sorted(self.counts.items())]
        # The size of the closed file, as `kneesim bag info` and `ros2 bag info` give it (the
        # payload bytes alone leave out the chunk, index and summary records).
        size = format_size(bag_size(self.bag_path.glob("*.mcap")))
        self.get_logger().info(f"bag {self.bag_path} closed: {total} messages, {size} on "
                               f"{len(self.counts)} topics\n" + "\n".join(lines))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="kneesim-recorder", description=__doc__.splitlines()[0])
    parser.add_argument("--output", "-o", help="bag directory to create (default: a timestamped one under "
                        "--bags-dir)")
    parser.add_argument("--bags-dir", default="bags", help="folder of the timestamped bags")
    parser.add_argument("--topics", nargs="+", help="record only these topics (default: all)")
    parser.add_argument("--exclude", help="regular expression of topics not to record")
    parser.add_argument("--flush-interval", type=float, default=0.5, help="chunk flush period [s]")
    parser.add_argument("--max-chunk-bytes", type=int, default=1 << 20, help="flush a chunk at this size [B]")
    parser.add_argument("--discovery-period", type=float, default=1.0, help="graph re-poll period [s]")
    parser.add_argument("--batch-period", type=float, default=0.005,
                        help="take the queued messages at most this often [s]; 0: as each one arrives")
    parser.add_argument("--drain", type=float, default=0.3,
                        help="after SIGINT/SIGTERM, keep taking queued messages for this long [s]")
    parser.add_argument("--domain-id", type=int, help="ROS domain id (default: ROS_DOMAIN_ID)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args, ros_args = build_parser().parse_known_args(argv)
    for name, value in (("flush-interval", args.flush_interval), ("discovery-period", args.discovery_period),
                        ("max-chunk-bytes", args.max_chunk_bytes)):
        if not value > 0:
            print(f"kneesim-recorder: --{name} must be > 0, got {value}", file=sys.stderr)
            return 2
    if not 0 <= args.batch_period <= 1.0:
        print(f"kneesim-recorder: --batch-period must be in [0, 1] s, got {args.batch_period}", file=sys.stderr)
        return 2
    bag_path = Path(args.output) if args.output else default_bag_path(args.bags_dir)
    if bag_path.exists():
        if not _killed_bag(bag_path):
            print(f"kneesim-recorder: {bag_path} exists already, not overwriting", file=sys.stderr)
            return 2
        # A recorder restarted after a crash: its bag stays as it is (kneesim bag recover
        # completes it), this one records the rest of the experiment into the next part.
        previous, bag_path = bag_path, next_part(bag_path)
        print(f"kneesim-recorder: {previous} is the bag of a recorder that did not finish; "
              f"recording the rest into {bag_path}", file=sys.stderr)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", DISCOVERY_RANGE)
    stop = []
    # Our own handlers: rclpy's would shut the context down before the bag is closed.
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stop.append(signum))
    rclpy.init(args=[sys.argv[0], *ros_args], domain_id=args.domain_id,
               signal_handler_options=SignalHandlerOptions.NO)
    try:
        recorder = Recorder(bag_path, args.topics, args.exclude, args.flush_interval, args.max_chunk_bytes,
                            args.discovery_period)
    except (OSError, WriterError, re.error) as error:
        print(f"kneesim-recorder: cannot record to {bag_path}: {error}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    print(f"recording to {bag_path}", flush=True)
    executor = SingleThreadedExecutor()
    executor.add_node(recorder)
    try:
        while not stop:
            executor.spin_once(timeout_sec=0.1)
            recorder.drain()
            # Waking for every sample of several 1 kHz topics costs an executor turn each;
            # letting a few milliseconds queue up (the queues hold 10 s) takes them in one drain.
            if args.batch_period > 0:
                time.sleep(args.batch_period)
        # Take what the DDS queues already hold before closing.
        end = time.monotonic() + args.drain
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.02)
            recorder.drain()
    finally:
        recorder.close()
        executor.shutdown()
        recorder.destroy_node()
        rclpy.try_shutdown()
    print(f"bag: {bag_path}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
