"""Benchmark: what checking each message's publisher (issue 24) costs a 1 kHz subscriber.

The plant takes /knee/torque_command and fsm_ic its sensor topics through
``node_support.HotTopics``; a :class:`~kneesim_core.node_support.Guarded`
subscription is taken with ``rcl_take_serialized_message`` (through ctypes,
for the publisher's GID) and the GID looked up in ``SenderGuard``'s table,
instead of rclpy's ``take_message``. This publishes ``--messages`` joint
states of the contract's layout to two subscriptions of one node, one plain
``Decoded`` and one ``Guarded``, lets them arrive, then times taking and
decoding each queue, alternately ``--rounds`` times; it prints the cost per
message of each and their ratio (guarded / plain), measured in the same run.

Usage::

    python benchmarks/guarded_take.py [--messages 5000] [--rounds 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import rclpy
from kneesim_core.node_support import (
    Decoded,
    Guarded,
    HotTopics,
    SenderGuard,
    joint_state_template,
    subscription,
)
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from kneesim_core import contract as c


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--messages", type=int, default=5000)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    rclpy.init(domain_id=90 + os.getpid() % 10)
    node = rclpy.create_node("bench_guarded_take")
    template = joint_state_template("position", "velocity", "effort")
    got = {"plain": 0, "guarded": 0}

    def counter(name: str):
        def on_values(values: tuple) -> None:
            got[name] += 1
        return on_values

    guard = SenderGuard(node, c.JOINT_STATE, node.get_name(), lambda message: None)
    plain = subscription(node, c.JOINT_STATE, Decoded(template, lambda msg: (), counter("plain")))
    guarded = subscription(node, c.JOINT_STATE, Guarded(guard, Decoded(template, lambda msg: (),
                                                                       counter("guarded"))))
    depth = QoSProfile(depth=args.messages, history=HistoryPolicy.KEEP_LAST,
                       reliability=ReliabilityPolicy.RELIABLE)
    publisher = node.create_publisher(c.msg_type(c.JOINT_STATE.type), c.JOINT_STATE.name, depth)
    hot = {"plain": HotTopics(node, [plain]), "guarded": HotTopics(node, [guarded])}
    while publisher.get_subscription_count() < 2:
        time.sleep(0.05)
    time.sleep(1.0)  # discovery: the graph knows the publisher's node
    costs: dict[str, list[float]] = {"plain": [], "guarded": []}
    for _ in range(args.rounds):
        for k in range(args.messages):
            publisher.publish(template.pack(k // 1000, k % 1000 * 1_000_000, 0.1, 0.2, 0.3))
        time.sleep(1.0)  # every message is in both queues
        for name in ("plain", "guarded"):
            before = got[name]
            start = time.perf_counter()
            while hot[name].spin_once(0.0):
                pass
            taken = got[name] - before
            costs[name].append((time.perf_counter() - start) / max(taken, 1) * 1e6)
            assert taken == args.messages, (name, taken)
    plain_us, guarded_us = statistics.median(costs["plain"]), statistics.median(costs["guarded"])
    print(f"per message, median of {args.rounds} rounds of {args.messages}: plain take {plain_us:.1f} us, "
          f"guarded take (GID checked) {guarded_us:.1f} us; ratio {guarded_us / plain_us:.2f} "
          f"(+{guarded_us - plain_us:.1f} us a message, {(guarded_us - plain_us) / 10:.2f} % of a 1 ms period)")
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
