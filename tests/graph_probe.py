"""An independent plain-rclpy subscriber of every contract topic, for the graph tests.

Run as a process (``python tests/graph_probe.py --out FILE``): it subscribes
each topic of :data:`kneesim_core.contract.TOPICS` with the contract's type and
QoS, prints ``ready`` once subscribed, with ``--progress FILE`` rewrites FILE twice
a second with its message counts and the number of publishers each subscription
has matched, and on SIGINT/SIGTERM writes JSON with,
per topic: the message count, the types the graph reports for the topic, the
header stamps [ns] of stamped messages, and the data of Float64MultiArray
and String messages that are not per-sample (updates, impedance, phases), and
the gait events' (t, from, to).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path

import rclpy
from kneesim_core.codecs import decode_fsm_state, decode_status
from kneesim_core.node_support import HotTopics, spin_hot
from rclpy.clock import Clock, ClockType
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from kneesim_core import contract as c


class Probe(Node):
    def __init__(self, topics: list[c.Topic], progress: Path | None = None) -> None:
        super().__init__("graph_probe")
        self.counts = {t.name: 0 for t in topics}
        self.stamps: dict[str, list[int]] = {t.name: [] for t in topics}
        self.data: dict[str, list] = {t.name: [] for t in topics}
        self.types: dict[str, list[str]] = {}
        self.subs = {topic.name: self.create_subscription(c.msg_type(topic.type), topic.name,
                                                          lambda msg, t=topic: self._on(t, msg),
                                                          c.qos_profile(topic.qos))
                     for topic in topics}
        # The graph's view of the types, while the publishers are alive.
        self.create_timer(1.0, self._look, clock=Clock(clock_type=ClockType.STEADY_TIME))
        if progress is not None:
            self.create_timer(0.5, lambda: self._write_counts(progress),
                              clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _write_counts(self, path: Path) -> None:
        partial = path.with_suffix(".partial")
        publishers = {name: sub.get_publisher_count() for name, sub in self.subs.items()}
        partial.write_text(json.dumps({"counts": self.counts, "publishers": publishers}))
        partial.replace(path)  # atomic: a reader never sees half a file

    def _look(self) -> None:
        for name, types in self.get_topic_names_and_types():
            if name in self.counts:
                self.types[name] = sorted(set(self.types.get(name, [])) | set(types))

    def _on(self, topic: c.Topic, msg) -> None:
        self.counts[topic.name] += 1
        header = getattr(msg, "header", None)
        if header is not None:
            self.stamps[topic.name].append(header.stamp.sec * 1_000_000_000 + header.stamp.nanosec)
        if topic.name == c.FSM_STATE.name:
            self.stamps[topic.name].append(round(decode_fsm_state(msg).t * 1e9))
        elif topic.type.endswith("Float64MultiArray") or topic.type.endswith("String"):
            self.data[topic.name].append(list(msg.data) if hasattr(msg.data, "__len__")
                                         and not isinstance(msg.data, str) else msg.data)
        elif topic.name in (c.GAIT_EVENT.name, c.TUNER_UPDATE.name, c.FAULT.name, c.TRUTH_EVENT.name):
            status = decode_status(msg)
            self.data[topic.name].append({"name": status.name, "message": status.message, **status.values})

    def result(self) -> dict:
        return {"counts": self.counts, "stamps": self.stamps, "data": self.data, "types": self.types}


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", required=True)
    parser.add_argument("--topics", nargs="*", help="only these contract topics")
    parser.add_argument("--progress", type=Path, help="rewrite this file with the counts every 0.5 s")
    args = parser.parse_args()
    topics = [t for t in c.TOPICS if not args.topics or t.name in args.topics]
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stop.append(signum))
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    probe = Probe(topics, args.progress)
    executor = SingleThreadedExecutor()
    executor.add_node(probe)
    print("ready", flush=True)
    # The executor costs ~0.15 ms per message: take the 1 kHz topics like the nodes do.
    spin_hot(probe, executor, done=lambda: bool(stop))
    hot = HotTopics(probe, list(probe.subscriptions))
    while hot.spin_once(0.2):  # drain what is still queued, then report
        pass
    Path(args.out).write_text(json.dumps(probe.result()))
    probe.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
