"""The private rclpy and rcl API that kneesim_core.node_support relies on, exercised as it uses it.

rclpy (Jazzy) has no public way to wait on a few subscriptions without an executor, to take a message
serialised, or to learn the publisher of a message (issue 21, point 2: see the comment above
``node_support.HotTopics``). These calls are private and may change with an rclpy release; this test
fails when one does, before the graph does.
"""

from __future__ import annotations

import os
import time

import rclpy
from kneesim_core.node_support import GidTake
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray

from kneesim_core import contract as c

TOPIC = "/private_api_probe"


def test_wait_set_take_and_publisher_gid_work_as_node_support_uses_them() -> None:
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=1 + (os.getpid() * 7 + 3) % 100)
    node = rclpy.create_node("private_api_probe", context=context)
    try:
        qos = c.qos_profile(c.Qos(10))
        pub = node.create_publisher(Float64MultiArray, TOPIC, qos)
        plain = node.create_subscription(Float64MultiArray, TOPIC, lambda _msg: None, qos)
        guarded = node.create_subscription(Float64MultiArray, TOPIC, lambda _msg: None, qos)
        taker = GidTake(guarded)  # rcl_take_serialized_message through ctypes on handle.pointer
        # HotTopics' wait set: rclpy_implementation.WaitSet(subscriptions, guards, timers, clients,
        # services, events, context handle), cleared and refilled before each wait.
        wait_set = rclpy_implementation.WaitSet(2, 0, 0, 0, 0, 0, context.handle)
        end = time.monotonic() + 10
        while pub.get_subscription_count() < 2:
            assert time.monotonic() < end, "the subscriptions did not match"
            time.sleep(0.01)
        pub.publish(Float64MultiArray(data=[1.5, -2.0]))
        ready: list = []
        end = time.monotonic() + 10
        while plain.handle.pointer not in ready or guarded.handle.pointer not in ready:
            assert time.monotonic() < end, "the wait set never reported both subscriptions ready"
            wait_set.clear_entities()
            wait_set.add_subscription(plain.handle)
            wait_set.add_subscription(guarded.handle)
            wait_set.wait(int(0.1 * 1e9))
            ready = wait_set.get_ready_entities("subscription")
        # take_message(type, raw=True): the serialised message as bytes, first in a tuple.
        taken = plain.handle.take_message(Float64MultiArray, True)
        assert isinstance(taken[0], bytes)
        assert list(deserialize_message(taken[0], Float64MultiArray).data) == [1.5, -2.0]
        data, gid, source_ns = taker.take()
        assert list(deserialize_message(data, Float64MultiArray).data) == [1.5, -2.0]
        assert source_ns > 0
        # The GID is the publisher's as the graph reports it (what SenderGuard compares with).
        info, = node.get_publishers_info_by_topic(TOPIC)
        assert bytes(info.endpoint_gid)[:len(gid)] == gid and len(gid) == 16
        assert taker.take() is None  # nothing more to take
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
