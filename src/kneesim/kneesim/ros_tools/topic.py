"""``kneesim topic list|echo|hz``: inspect a live graph with rclpy's graph API.

The native stand-ins for ``ros2 topic`` (ros2cli is not on PyPI): the topic
list comes from ``get_topic_names_and_types``, ``echo`` subscribes with the
publishers' QoS (so latched topics show their last value) and prints messages
as YAML-like text, ``hz`` measures the receive intervals of a raw subscription.
"""

from __future__ import annotations

import array
import json
import math
import os
import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import fields, is_dataclass
from typing import Any

import numpy as np
import rclpy
import yaml
from kneesim_core.contract import DISCOVERY_RANGE, msg_type
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from kneesim.ros_tools.recorder_node import subscription_qos


def to_plain(msg: Any) -> Any:
    """A message (rclpy or ``rosbags``) as nested dicts, lists and scalars."""
    if hasattr(msg, "get_fields_and_field_types"):
        return {name: to_plain(getattr(msg, name)) for name in msg.get_fields_and_field_types()}
    if is_dataclass(msg) and not isinstance(msg, type):
        # rosbags messages: constants are upper-case class attributes, not fields
        return {f.name: to_plain(getattr(msg, f.name)) for f in fields(msg) if not f.name.startswith("__")
                and not f.name.isupper()}
    if isinstance(msg, np.ndarray | array.array | list | tuple | bytes):
        return [to_plain(v) for v in msg]
    if isinstance(msg, np.generic):
        return msg.item()
    return msg


def to_yaml(msg: Any) -> str:
    """YAML-like text of a message, in the layout of ``ros2 topic echo``."""
    value = msg if isinstance(msg, dict) else to_plain(msg)
    lines = []
    for key, item in value.items():
        if isinstance(item, dict):
            lines.append(f"{key}:")
            lines.extend(f"  {line}" for line in to_yaml(item).splitlines())
        elif isinstance(item, list) and item and isinstance(item[0], dict):
            lines.append(f"{key}:")
            for element in item:
                body = to_yaml(element).splitlines() or ["{}"]
                lines.append(f"- {body[0]}")
                lines.extend(f"  {line}" for line in body[1:])
        elif isinstance(item, list):
            lines.append(f"{key}: [{', '.join(_scalar(v) for v in item)}]")
        else:
            lines.append(f"{key}: {_scalar(item)}")
    return "\n".join(lines)


def _scalar(value: Any) -> str:
    if isinstance(value, str):
        # Plain where YAML reads the text back as this same string, else a (JSON = YAML) quoted string.
        try:
            plain = (bool(value) and value.strip() == value and "\n" not in value
                     and yaml.safe_load(value) == value)
        except yaml.YAMLError:
            plain = False
        return value if plain else json.dumps(value)
    if isinstance(value, float):
        return repr(value)
    return str(value)


def interval_stats(stamps_ns: list[int] | np.ndarray) -> dict[str, float]:
    """Rate [Hz] and min/max/mean/std of the intervals [s] between receive times [ns]."""
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    if stamps.size < 2:
        return {"rate_hz": 0.0, "min_s": math.nan, "max_s": math.nan, "mean_s": math.nan, "std_s": math.nan,
                "n": float(stamps.size)}
    dt = np.diff(stamps) * 1e-9
    mean = float(dt.mean())
    return {"rate_hz": 1.0 / mean if mean > 0 else math.inf, "min_s": float(dt.min()), "max_s": float(dt.max()),
            "mean_s": mean, "std_s": float(dt.std()), "n": float(stamps.size)}


class _Session:
    """An rclpy context and node for one command, closed on exit."""

    def __init__(self, domain_id: int | None, use_sim_time: bool = False) -> None:
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", DISCOVERY_RANGE)
        self.rclpy = rclpy
        # Python's own SIGINT handling: Ctrl-C raises KeyboardInterrupt between spins.
        rclpy.init(domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
        # use_sim_time: the node's clock follows /clock, as ros2cli's --use-sim-time.
        self.node = rclpy.create_node(f"kneesim_topic_{os.getpid()}", parameter_overrides=[
            Parameter("use_sim_time", Parameter.Type.BOOL, use_sim_time)])

    def __enter__(self) -> _Session:
        return self

    def __exit__(self, *exc: object) -> None:
        self.node.destroy_node()
        self.rclpy.try_shutdown()

    def spin_for(self, seconds: float, until: Callable[[], bool] = lambda: False) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end and not until():
            self.rclpy.spin_once(self.node, timeout_sec=min(0.05, max(0.0, end - time.monotonic())))

    def wait_for_topic(self, topic: str, wait_s: float) -> tuple[str, list[Any]] | None:
        """The topic's type and its publishers' QoS once it has a publisher, or None after ``wait_s``."""
        end = time.monotonic() + wait_s
        while True:
            types = dict(self.node.get_topic_names_and_types()).get(topic)
            offered = [i.qos_profile for i in self.node.get_publishers_info_by_topic(topic)]
            if types and offered:
                return types[0], offered
            if time.monotonic() >= end:
                return None
            self.spin_for(0.1)


def list_topics(wait_s: float = 3.0, domain_id: int | None = None) -> list[tuple[str, str, int, int]]:
    """``(name, type, publishers, subscribers)`` of every topic discovered within ``wait_s``.

    It spins for the whole of ``wait_s`` (ros2cli's ``--spin-time`` without a
    daemon): there is no sign that discovery is complete, and a list that has
    stopped changing is not one (on a loaded machine a remote topic took 1.8 s
    to appear). A participant that misses Fast DDS's initial announcements is
    found at its next periodic one, up to 3 s later: hence the default.
    """
    with _Session(domain_id) as session:
        session.spin_for(wait_s)
        node = session.node
        return [(name, ",".join(types), node.count_publishers(name), node.count_subscribers(name))
                for name, types in node.get_topic_names_and_types()]


def echo(topic: str, count: int | None = None, wait_s: float = 5.0, domain_id: int | None = None,
         out: Any = sys.stdout) -> int:
    """Print ``count`` messages of ``topic`` (default: until Ctrl-C); the number printed."""
    with _Session(domain_id) as session:
        found = session.wait_for_topic(topic, wait_s)
        if found is None:
            raise LookupError(f"no publisher on {topic} within {wait_s} s")
        msgtype, offered = found
        printed = []

        def show(msg: Any) -> None:
            if count is None or len(printed) < count:
                print(to_yaml(msg) + "\n---", file=out, flush=True)
                printed.append(1)

        session.node.create_subscription(msg_type(msgtype), topic, show, subscription_qos(offered, 100))
        while count is None or len(printed) < count:
            session.spin_for(0.2, lambda: count is not None and len(printed) >= count)
        return len(printed)


def hz(topic: str, window_s: float = 5.0, duration_s: float | None = None, wait_s: float = 5.0,
       domain_id: int | None = None, out: Any = sys.stdout, use_sim_time: bool = False) -> dict[str, float]:
    """Report the receive rate of ``topic`` every second over the last ``window_s``; the last report.

    Receive times are wall-clock times, or with ``use_sim_time`` the sim time of ``/clock`` at
    each arrival (``ros2 topic hz --use-sim-time``): a 1 kHz sim-time topic then reads 1 kHz
    whatever the real-time factor. Sim time only advances in ``/clock``'s steps (10 ms for the
    plant's default), so the mean rate is exact over the window while min/max show that step.
    The window ``window_s`` is of the same clock; a clock that goes back (a restarted plant)
    starts the window afresh.
    """
    with _Session(domain_id, use_sim_time) as session:
        found = session.wait_for_topic(topic, wait_s)
        if found is None:
            raise LookupError(f"no publisher on {topic} within {wait_s} s")
        msgtype, offered = found
        stamps: deque[int] = deque()
        clock = session.node.get_clock()

        def arrived(data: bytes, info: dict[str, Any]) -> None:
            now = clock.now().nanoseconds if use_sim_time else info["received_timestamp"]
            if use_sim_time and (now == 0 or (stamps and now < stamps[-1])):
                stamps.clear()  # no /clock yet, or it went back
                if now == 0:
                    return
            stamps.append(now)

        session.node.create_subscription(msg_type(msgtype), topic, arrived, subscription_qos(offered, 1000),
                                         raw=True)
        end = math.inf if duration_s is None else time.monotonic() + duration_s
        stats = interval_stats([])
        while time.monotonic() < end:
            session.spin_for(min(1.0, end - time.monotonic()))
            while stamps and stamps[-1] - stamps[0] > window_s * 1e9:
                stamps.popleft()
            stats = interval_stats(list(stamps))
            if stats["n"] >= 2:
                print(f"average rate: {stats['rate_hz']:.3f}\n\tmin: {stats['min_s']:.6f}s max: "
                      f"{stats['max_s']:.6f}s std dev: {stats['std_s']:.6f}s window: {int(stats['n'])}",
                      file=out, flush=True)
            else:
                print("no new messages", file=out, flush=True)
        return stats


def main(args: Any) -> int:
    """Entry of ``kneesim topic``; ``args`` from the CLI parser."""
    try:
        if args.topic_command == "list":
            for name, msgtype, pubs, subs in list_topics(args.wait, args.domain_id):
                counts = f"  ({pubs} publishers, {subs} subscribers)" if args.verbose else ""
                print(f"{name} [{msgtype}]{counts}")
        elif args.topic_command == "echo":
            echo(args.topic, args.count, args.wait, args.domain_id)
        else:
            hz(args.topic, args.window, args.duration, args.wait, args.domain_id,
               use_sim_time=args.use_sim_time)
    except LookupError as error:
        print(f"kneesim topic {args.topic_command}: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 0
    return 0
