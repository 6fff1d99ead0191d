"""What one publish of the 1 kHz loop's messages costs the sending thread: message object vs CdrTemplate.

For each per-sample message of the graph (the joint state, the pylon wrench,
the torque command, the /knee/fsm/state row) this times ``publish`` of the
message object, as rclpy converts and serialises it, against ``publish`` of
the bytes a :class:`kneesim_core.node_support.CdrTemplate` packs, with 0 and then
1 subscriber process (typed, as fsm_ic and the plant subscribe). One message
goes out per millisecond, as in the loop, so the subscriber keeps up; each row
prints the median time of the ``publish`` call alone (not the setting of the
message's fields, nor the template's ``pack``), both ways, and their ratio,
measured in the same run.

Run: ``.venv/bin/python benchmarks/publish_cost.py [--count 5000]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import textwrap
import time
from array import array

import rclpy
from kneesim_core.node_support import (
    fsm_state_template,
    joint_state_template,
    multiarray,
    pylon_wrench_template,
)

from kneesim_core import contract as c

TOPIC_PREFIX = "/bench_publish"
PERIOD_S = 0.001
SUBSCRIBER = textwrap.dedent("""
    import sys, rclpy
    from rclpy.executors import ExternalShutdownException
    from kneesim_core import contract as c
    rclpy.init()
    node = rclpy.create_node("bench_subscriber")
    for topic in (c.JOINT_STATE, c.PYLON_WRENCH, c.FSM_STATE):
        node.create_subscription(c.msg_type(topic.type), sys.argv[1] + topic.name, lambda msg: None,
                                 c.qos_profile(topic.qos))
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
""")


def _messages():
    """(name, topic, fill a message object for step i, template pack args for step i) per message."""
    joint = c.msg_type(c.JOINT_STATE.type)(name=[c.JOINT_NAME])
    wrench = c.msg_type(c.PYLON_WRENCH.type)()
    wrench.header.frame_id = c.WRENCH_FRAME
    state = multiarray((("field", len(c.FSM_STATE_FIELDS)),))

    def joint_msg(i):
        joint.header.stamp.sec, joint.header.stamp.nanosec = i, i
        joint.position, joint.velocity, joint.effort = array("d", (0.1,)), array("d", (0.2,)), array("d", (i,))
        return joint

    def wrench_msg(i):
        wrench.header.stamp.sec, wrench.header.stamp.nanosec = i, i
        wrench.wrench.force.z = float(i)
        return wrench

    def state_msg(i):
        state.data = array("d", (i, 0.1, 0.2, 700.0, 3.0, 1.0))
        return state

    joint_template = joint_state_template("position", "velocity", "effort")
    wrench_template, state_template = pylon_wrench_template(), fsm_state_template()
    return (
        ("joint_state", c.JOINT_STATE, joint_msg, lambda i: joint_template.pack(i, i, 0.1, 0.2, float(i))),
        ("pylon_wrench", c.PYLON_WRENCH, wrench_msg, lambda i: wrench_template.pack(i, i, float(i))),
        ("fsm_state", c.FSM_STATE, state_msg, lambda i: state_template.pack(i, 0.1, 0.2, 700.0, 3.0, 1.0)),
    )


def _per_publish_us(publisher, make, count: int) -> float:
    """Median time of one ``publish(make(i))`` [us], one message per millisecond as in the loop."""
    times = []
    for i in range(count):
        msg = make(i)
        start = time.perf_counter()
        publisher.publish(msg)
        times.append(time.perf_counter() - start)
        time.sleep(PERIOD_S)
    return statistics.median(times) * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=3000,
                        help="publishes per message, way and subscriber count")
    parser.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "91")))
    args = parser.parse_args()
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    os.environ.update(env)
    rclpy.init()
    node = rclpy.create_node("bench_publisher")
    messages = _messages()
    publishers = {name: node.create_publisher(c.msg_type(topic.type), TOPIC_PREFIX + topic.name,
                                              c.qos_profile(topic.qos)) for name, topic, _, _ in messages}
    print(f"{'message':14s} {'subscribers':>11s} {'object us':>10s} {'template us':>12s} {'ratio':>6s}")
    subscriber = None
    try:
        for readers in (0, 1):
            if readers:
                subscriber = subprocess.Popen([sys.executable, "-c", SUBSCRIBER, TOPIC_PREFIX], env=env)
                deadline = time.monotonic() + 20.0
                while any(p.get_subscription_count() < 1 for p in publishers.values()):
                    if time.monotonic() > deadline:
                        raise SystemExit("the subscriber process did not match within 20 s")
                    time.sleep(0.05)
                time.sleep(0.5)
            for name, _, make_object, make_bytes in messages:
                publisher = publishers[name]
                _per_publish_us(publisher, make_object, args.count // 10)  # warm-up
                typed = _per_publish_us(publisher, make_object, args.count)
                packed = _per_publish_us(publisher, make_bytes, args.count)
                print(f"{name:14s} {readers:11d} {typed:10.1f} {packed:12.1f} {packed / typed:6.2f}",
                      flush=True)
    finally:
        if subscriber is not None:
            subscriber.terminate()
            subscriber.wait(timeout=10)
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
