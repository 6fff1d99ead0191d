"""``kneesim bag play``: republish a bag's messages over ROS with their recorded timing.

The one part of the bag tools that needs rclpy (reading, inspecting and recovering bags,
:mod:`kneesim.ros_tools.bag`, does not).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import rclpy
import yaml
from kneesim_core.contract import CLOCK, TOPICS, Qos, msg_type, qos_profile
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

from kneesim.ros_tools.bag import BagError, RawMessage, info, read_raw

NOT_REPLAYED = ("/rosout", "/parameter_events")  # unless asked for by name


def qos_from_offered(offered: str, fallback_depth: int = 1000) -> Any:
    """The rclpy QoS profile to replay a topic with, from its recorded ``offered_qos_profiles``.

    Reliability and durability follow the recorded publishers (transient_local
    only if all were, reliable only if all were), so latched topics are
    republished latched. The depth of a volatile topic is ``fallback_depth``:
    DDS discovery does not carry the publisher's depth, and a deep queue keeps a
    fast replay from overwriting samples a slow subscriber has not yet taken.
    """
    try:
        profiles = yaml.safe_load(offered) or []
    except yaml.YAMLError:
        profiles = []
    reliable = all(p.get("reliability") != "best_effort" for p in profiles)
    latched = bool(profiles) and all(p.get("durability") == "transient_local" for p in profiles)
    depth = max([int(p.get("depth", 0)) for p in profiles] + [1]) if latched else fallback_depth
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def replay_qos(topic: str, offered: str, fallback_depth: int = 1000) -> Any:
    """QoS to replay ``topic`` with: the contract's for a graph topic (a deep queue if
    volatile, its own depth if latched, which discovery does not record), else
    :func:`qos_from_offered`."""
    spec = next((t.qos for t in TOPICS if t.name == topic), None)
    if spec is None:
        return qos_from_offered(offered, fallback_depth)
    depth = spec.depth if spec.transient_local else max(spec.depth, fallback_depth)
    return qos_profile(Qos(depth, spec.reliable, spec.transient_local))


@dataclass
class PlayResult:
    """What :func:`play` published."""

    counts: dict[str, int]
    wall_s: float
    bag_s: float
    problems: list[str]


def play(bag: str | Path, rate: float = 1.0, topics: Iterable[str] | None = None, clock: bool = False,
         wait_for_subscribers_s: float = 0.0, delay_s: float = 0.0, start_offset_s: float = 0.0,
         duration_s: float | None = None, node: Any = None) -> PlayResult:
    """Republish a bag's messages with their recorded timing, scaled by ``rate``.

    Parameters
    ----------
    bag : path
        Bag directory or ``.mcap`` file (a truncated bag plays up to its last complete chunk).
    rate : float
        Playback speed: 2 plays twice as fast; 0 plays as fast as possible.
    topics : iterable of str, optional
        Only these topics (default: all recorded topics but ``/rosout`` and
        ``/parameter_events``: replayed logs and parameter events would pollute
        the live graph's own).
    clock : bool
        Publish ``/clock`` (rosgraph_msgs/Clock) with each message's recorded
        (receive, wall-clock) time before the message, as ``ros2 bag play
        --clock`` does. The recorded ``/clock`` topic is then not replayed. To
        replay the sim-time graph, leave this off: its recorded ``/clock`` (sim
        time, matching the header stamps) is replayed like any topic.
    wait_for_subscribers_s : float
        Before playing, wait up to this long [s] until every played topic has a
        matched subscription (DDS discovery takes a moment; a publisher that
        starts sending at once loses the first messages).
    delay_s : float
        Extra wait [s] before the first message.
    start_offset_s : float
        Start this far [s] after the bag's first message (``ros2 bag play
        --start-offset``). The latest message before that point on each latched
        topic (``/knee/phase``) is published first, so the graph starts in the
        state the bag was in.
    duration_s : float, optional
        Play only this much [s] of bag time from the start point
        (``--playback-duration``); default: to the end.
    node : rclpy Node, optional
        Publish from this node (default: a new ``kneesim_bag_player`` node in an
        rclpy context initialised here).
    """
    if rate < 0:
        raise ValueError(f"rate must be >= 0, got {rate}")
    if start_offset_s < 0 or (duration_s is not None and duration_s <= 0):
        raise ValueError(f"start offset must be >= 0 and duration > 0, got {start_offset_s}, {duration_s}")
    summary = info(bag)
    selected = set(summary.topics) - set(NOT_REPLAYED) if topics is None else set(topics)
    unknown = selected - set(summary.topics)
    if unknown:
        raise BagError(f"{summary.path}: no topics {sorted(unknown)} in the bag")
    if clock:
        selected.discard("/clock")
    own = node is None
    if own:
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node("kneesim_bag_player")
    try:
        publishers = {name: node.create_publisher(msg_type(t.msgtype), name, replay_qos(name, t.offered_qos))
                      for name, t in summary.topics.items() if name in selected}
        clock_pub = None
        if clock:
            clock_pub = node.create_publisher(Clock, CLOCK.name, qos_profile(CLOCK.qos))
        deadline = time.monotonic() + wait_for_subscribers_s
        while time.monotonic() < deadline and any(p.get_subscription_count() == 0 for p in publishers.values()):
            time.sleep(0.05)
        time.sleep(delay_s)
        counts = dict.fromkeys(publishers, 0)
        problems: list[str] = []
        first = last_clock = None
        window_start = summary.start_ns + round(start_offset_s * 1e9)
        window_end = None if duration_s is None else window_start + round(duration_s * 1e9)
        latched = {name for name, p in publishers.items()
                   if p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL}
        state_before: dict[str, RawMessage] = {}  # latest latched message before the window
        wall0 = time.monotonic()
        for message in read_raw(bag, publishers, problems):
            if message.log_time_ns < window_start:
                if message.topic in latched:
                    state_before[message.topic] = message
                continue
            if window_end is not None and message.log_time_ns > window_end:
                break
            if first is None:
                first = message.log_time_ns
                for held in state_before.values():
                    publishers[held.topic].publish(held.data)
                    counts[held.topic] += 1
            if rate > 0:
                wait = wall0 + (message.log_time_ns - first) * 1e-9 / rate - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
            if clock_pub is not None and (last_clock is None or message.log_time_ns > last_clock):
                stamp = Clock()
                stamp.clock.sec, stamp.clock.nanosec = divmod(message.log_time_ns, 1_000_000_000)
                clock_pub.publish(stamp)
                last_clock = message.log_time_ns
            publishers[message.topic].publish(message.data)
            counts[message.topic] += 1
        wall = time.monotonic() - wall0
        # Reliable samples still in flight are lost if the process exits now.
        for publisher in publishers.values():
            publisher.wait_for_all_acked(Duration(seconds=5))
        last = summary.end_ns if window_end is None else min(summary.end_ns, window_end)
        bag_s = 0.0 if first is None else (last - first) * 1e-9
        return PlayResult(counts, wall, bag_s, problems)
    finally:
        if own:
            node.destroy_node()
            rclpy.try_shutdown()


def main_play(bag: str, rate: float, topics: list[str] | None, clock: bool, wait_s: float,
              delay_s: float, start_offset_s: float = 0.0, duration_s: float | None = None) -> int:
    """``kneesim bag play BAG``."""
    try:
        result = play(bag, rate, topics, clock, wait_s, delay_s, start_offset_s, duration_s)
    except (BagError, ValueError) as error:
        print(f"kneesim bag play: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("kneesim bag play: interrupted", file=sys.stderr)
        return 130
    for problem in result.problems:
        print(f"kneesim bag play: warning: {problem}", file=sys.stderr)
    total = sum(result.counts.values())
    print(f"played {total} messages on {len(result.counts)} topics in {result.wall_s:.3f} s "
          f"(bag span {result.bag_s:.3f} s)")
    for name, count in sorted(result.counts.items()):
        print(f"  {name}: {count}")
    return 0


def play_command(args: argparse.Namespace) -> int:
    """``kneesim bag play BAG``: 0 played, 2 unreadable bag or bad options, 130 interrupted."""
    if args.domain_id is not None:
        os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)
    rate = 0.0 if args.as_fast_as_possible else args.rate
    return main_play(args.bag, rate, args.topics, args.clock, args.wait_for_subscribers, args.delay,
                     args.start_offset, args.playback_duration)
