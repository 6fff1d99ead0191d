"""The node-side helpers that need no running graph: serialised message templates and their reading,
the loop nodes' garbage-collection parameter."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from array import array

import numpy as np
import pytest
from kneesim_core.node_support import (
    CdrTemplate,
    Decoded,
    fsm_state_template,
    joint_state_template,
    pylon_wrench_template,
)
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore

from kneesim_core import contract as c

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
STAMPS = [(0, 0), (12, 999_999_999), (2**31 - 1, 1), (1_800, 500_000_000)]


def _values(rng: np.random.Generator, n: int) -> list[float]:
    """Random doubles over many magnitudes, with the special values a faulty sensor can give."""
    values = list(rng.normal(size=n) * 10.0 ** rng.integers(-12, 12, size=n))
    for k, special in enumerate((math.nan, math.inf, -math.inf, -0.0)[:n]):
        values[(k * 3) % n] = special if rng.random() < 0.5 else values[(k * 3) % n]
    return [float(v) for v in values]


@pytest.mark.parametrize("fields", [("position", "velocity", "effort"), ("effort",)])
def test_joint_state_template_deserialises_to_the_message_rclpy_would_send(fields):
    template = joint_state_template(*fields)
    cls = c.msg_type(c.JOINT_STATE.type)
    rng = np.random.default_rng(3)
    for sec, nanosec in STAMPS:
        values = _values(rng, len(fields))
        packed = template.pack(sec, nanosec, *values)
        msg = cls(name=[c.JOINT_NAME])
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
        for field, value in zip(fields, values, strict=True):
            setattr(msg, field, array("d", (value,)))
        # Bytes equal those of rclpy's serialiser only outside CDR alignment padding, which it
        # leaves uninitialised; so check what readers get. rosbags refuses a message with more
        # than 3 bytes after its end (rclpy's serialize_message gives the effort-only one 8).
        TYPESTORE.deserialize_cdr(packed, c.JOINT_STATE.type)
        back = deserialize_message(packed, cls)
        assert (back.header.stamp.sec, back.header.stamp.nanosec) == (sec, nanosec)
        assert list(back.name) == [c.JOINT_NAME]
        for field in ("position", "velocity", "effort"):
            expected = [values[fields.index(field)]] if field in fields else []
            np.testing.assert_array_equal(np.asarray(getattr(back, field)), expected)


def test_fsm_state_template_keeps_the_layout_and_packs_the_data():
    template = fsm_state_template()
    rng = np.random.default_rng(4)
    first_values = _values(rng, len(c.FSM_STATE_FIELDS))
    first = template.pack(*first_values)
    second_values = _values(rng, len(c.FSM_STATE_FIELDS))
    second = template.pack(*second_values)
    cls = c.msg_type(c.FSM_STATE.type)
    n = len(c.FSM_STATE_FIELDS)
    for packed, values in ((first, first_values), (second, second_values)):  # each pack is its own bytes
        back = deserialize_message(packed, cls)
        np.testing.assert_array_equal(np.asarray(back.data), values)
        assert [(d.label, d.size, d.stride) for d in back.layout.dim] == [("field", n, n)]
        np.testing.assert_array_equal(TYPESTORE.deserialize_cdr(packed, c.FSM_STATE.type).data, values)
        np.testing.assert_array_equal(template.unpack(packed), values)
    assert template.unpack(serialize_message(cls(data=[0.0] * n))) is None  # no layout: another message


def test_a_field_the_fill_does_not_set_or_types_differently_is_refused():
    cls = c.msg_type(c.PYLON_WRENCH.type)

    def stamp_only(msg, values):
        msg.header.stamp.sec, msg.header.stamp.nanosec = values[:2]

    with pytest.raises(ValueError, match="field 2"):
        CdrTemplate(cls(), stamp_only, "iId")

    def force_as_float(msg, values):
        msg.wrench.force.z = float(values[0])

    with pytest.raises(ValueError, match="field 0"):
        CdrTemplate(cls(), force_as_float, "i")  # an int code for a float64 field
    with pytest.raises(ValueError):
        joint_state_template("position").pack(1, 2)  # a value short


def test_unpack_reads_back_what_pack_and_rclpy_serialised():
    rng = np.random.default_rng(5)
    cls = c.msg_type(c.JOINT_STATE.type)
    template = joint_state_template("position", "velocity", "effort")
    for sec, nanosec in STAMPS:
        values = (sec, nanosec, *_values(rng, 3))
        np.testing.assert_array_equal(template.unpack(template.pack(*values)), values)
        # A typed publisher's message of the same layout: other padding bytes, same values.
        msg = cls(name=[c.JOINT_NAME], position=[values[2]], velocity=[values[3]], effort=[values[4]])
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
        np.testing.assert_array_equal(template.unpack(serialize_message(msg)), values)
    wrench = pylon_wrench_template()
    assert wrench.unpack(wrench.pack(3, 4, 812.5)) == (3, 4, 812.5)

    def load_first(msg, values):  # fields in another order than they lie in the message
        msg.wrench.force.z, msg.header.stamp.nanosec, msg.header.stamp.sec = values

    reordered = CdrTemplate(c.msg_type(c.PYLON_WRENCH.type)(), load_first, "dIi")
    assert reordered.unpack(reordered.pack(-12.5, 6, 5)) == (-12.5, 6, 5)


def test_unpack_refuses_a_message_of_another_layout():
    cls = c.msg_type(c.JOINT_STATE.type)
    template = joint_state_template("position", "velocity", "effort")
    others = [
        cls(name=["knee_prosthetix"], position=[0.1], velocity=[0.2], effort=[0.3]),  # a name as long
        cls(name=[c.JOINT_NAME], position=[0.1, 0.2], velocity=[0.2], effort=[0.3]),
        cls(name=[c.JOINT_NAME], position=[0.1], velocity=[0.2], effort=[]),
        cls(name=[c.JOINT_NAME, "ankle"], position=[0.1], velocity=[0.2], effort=[0.3]),
    ]
    for msg in others:
        assert template.unpack(serialize_message(msg)) is None, msg
    frame = c.msg_type(c.PYLON_WRENCH.type)()
    frame.header.frame_id = "world"  # another frame: the load is not the pylon's
    assert pylon_wrench_template().unpack(serialize_message(frame)) is None


def test_decoded_reads_other_layouts_through_its_message_reader():
    cls = c.msg_type(c.JOINT_STATE.type)
    seen = []

    def values_of(msg):
        return (msg.header.stamp.sec, len(msg.position))

    decoded = Decoded(joint_state_template("position", "velocity", "effort"), values_of, seen.append)
    template_values = decoded.decode(decoded.template.pack(7, 0, 1.0, 2.0, 3.0), cls)
    other = cls(name=[c.JOINT_NAME], position=[0.1, 0.2, 0.3])
    other.header.stamp.sec = 9
    assert template_values == (7, 0, 1.0, 2.0, 3.0)
    assert decoded.decode(serialize_message(other), cls) == (9, 3)
    decoded(other)  # as an executor calls it, with the message object
    assert seen == [(9, 3)]
    with pytest.raises(RuntimeError):
        decoded.decode(serialize_message(other)[:20], cls)  # truncated: rclpy cannot read it


# A process of one node that declares the loop nodes' gc parameter; its run() exits with the
# number of objects gc.freeze() moved out of the collector's generations (capped at 1).
GC_NODE = """
import gc, sys
from kneesim_core.node_support import GraphNode, declare, gc_param, run_node

class Node(GraphNode):
    def __init__(self):
        super().__init__("gc_probe")
        declare(self, [gc_param()])

    def run(self, executor):
        return min(gc.get_freeze_count(), 1)

sys.exit(run_node("gc_probe", Node))
"""


@pytest.mark.parametrize(("mode", "frozen"), [(None, 1), ("default", 0)])
def test_gc_parameter_freezes_the_start_up_s_objects_before_the_loop(mode, frozen):
    """``gc`` (freeze by default): run_nodes calls gc.freeze() once the node is built; default leaves
    Python's collector alone."""
    argv = [sys.executable, "-c", GC_NODE] + ([] if mode is None else ["--ros-args", "-p", f"gc:={mode}"])
    done = subprocess.run(argv, capture_output=True, text=True, timeout=60,
                          env={**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"})
    assert done.returncode == frozen, done.stderr[-2000:]
