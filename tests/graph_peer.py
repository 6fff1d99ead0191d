"""An rclpy peer of the node graph and the messages it forges, for the graph tests and ``benchmarks/soak.py``.

The peer is what someone testing a ROS graph would use: its own rclpy context
and node on the graph's domain, a second publisher on the graph's topics.
"""

from __future__ import annotations

import os
import time
from array import array

import rclpy
from rclpy.node import Node

from kneesim_core import contract as c

PEER = "bad_input_peer"
ROGUE_TORQUE_NM = 60.0  # a rogue node's torque commands
IMPOSTOR_TORQUE_NM = 61.0  # from a second node that names itself fsm_ic


class Peer:
    """The test's side of the graph: its own rclpy context and node on ``domain``."""

    def __init__(self, domain: int, name: str = PEER) -> None:
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = Node(name, context=self.context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.received: dict[str, list] = {}
        self.subscriptions = {}

    def listen(self, topic: c.Topic) -> list:
        messages = self.received.setdefault(topic.name, [])
        self.subscriptions[topic.name] = self.node.create_subscription(
            c.msg_type(topic.type), topic.name, messages.append, c.qos_profile(topic.qos))
        return messages

    def matched(self, topic: c.Topic) -> bool:
        """True once our subscription of ``topic`` is matched with a publisher."""
        return self.subscriptions[topic.name].get_publisher_count() > 0

    def publisher(self, topic: c.Topic):
        return self.node.create_publisher(c.msg_type(topic.type), topic.name, c.qos_profile(topic.qos))

    def spin_until(self, condition, timeout: float = 20.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if condition():
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return condition()

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def sample_pair(t: float, angle: float, load: float):
    """A forged sensor sample at sim time ``t`` [s]: (joint_state, pylon_wrench), knee ``angle`` [rad]
    at rest, axial ``load`` [N]."""
    joint = c.msg_type(c.JOINT_STATE.type)()
    wrench = c.msg_type(c.PYLON_WRENCH.type)()
    sec, nanosec = c.stamp_of(t)
    for msg in (joint, wrench):
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    joint.name = [c.JOINT_NAME]
    joint.position, joint.velocity, joint.effort = array("d", [angle]), array("d", [0.0]), array("d", [0.0])
    wrench.wrench.force.z = load
    return joint, wrench


def torque_command(stamp, name: str, efforts: list[float]):
    """A /knee/torque_command stamped ``stamp`` for joint ``name`` with ``efforts`` [Nm]."""
    msg = c.msg_type(c.TORQUE_COMMAND.type)()
    msg.header.stamp = stamp
    msg.name = [name]
    msg.effort = array("d", efforts)
    return msg


def just_after(stamp):
    """A stamp 1 ns after ``stamp``: the newest command the real-time plant would apply."""
    after = type(stamp)(sec=stamp.sec, nanosec=stamp.nanosec + 1)
    return after if after.nanosec < 1_000_000_000 else type(stamp)(sec=stamp.sec + 1, nanosec=0)
