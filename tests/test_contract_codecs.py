"""Issue 21, point 2: the tuner topics' codecs round-trip through rclpy serialisation and through rosbags.

Each topic with a codec in :mod:`kneesim_core.codecs` is encoded, serialised by rclpy (what DDS carries)
and by rosbags (what a bag holds, read back by the bag tools), and decoded again; a message that does
not have the layout is refused with a reason. The nodes use the same pair: no node module indexes
these topics' ``data`` by position.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from kneesim_core.codecs import (
    CodecError,
    Transitions,
    decode_action,
    decode_policy,
    decode_request,
    encode_action,
    encode_policy,
    encode_request,
)
from kneesim_core.phases import IMPEDANCE_SHAPE, N_PARAMS, N_PHASES, STATE_DIM
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import Float64MultiArray

from kneesim_core import contract as c

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
ROOT = Path(__file__).resolve().parents[1]
RNG = np.random.default_rng(21)


def _transitions(n: int) -> Transitions:
    return Transitions(RNG.integers(0, N_PHASES, n).astype(float), RNG.normal(size=(n, STATE_DIM)),
                       RNG.uniform(-1, 1, (n, N_PARAMS)), RNG.uniform(0, 3, n), RNG.normal(size=(n, STATE_DIM)))


def _through_the_wire(msg):
    """The message as rclpy delivers it, as rosbags reads it from a bag, and as rclpy reads what
    rosbags wrote (bags re-serialised by the bag tools)."""
    assert isinstance(msg, Float64MultiArray)
    wire = serialize_message(msg)
    yield deserialize_message(wire, Float64MultiArray)
    name = "std_msgs/msg/Float64MultiArray"
    from_bag = TYPESTORE.deserialize_cdr(wire, name)
    yield from_bag
    yield deserialize_message(bytes(TYPESTORE.serialize_cdr(from_bag, name)), Float64MultiArray)


def _layout(msg) -> list[tuple[str, int]]:
    return [(d.label, d.size) for d in msg.layout.dim]


@pytest.mark.parametrize("n_samples", [0, 1, 7])
def test_request_round_trips(n_samples) -> None:
    x = RNG.normal(size=(N_PHASES, STATE_DIM))
    samples = _transitions(n_samples)
    msg = encode_request(17, True, x, samples)
    assert _layout(msg) == list(c.STATE_DIMS) and msg.layout.data_offset == 2
    for received in _through_the_wire(msg):
        request = decode_request(received)
        assert request.index == 17 and request.reset is True
        np.testing.assert_array_equal(request.x, x)
        for got, sent in zip(request.samples, samples, strict=True):
            np.testing.assert_array_equal(got, sent)
        assert request.samples.rows().shape == (n_samples, len(c.SAMPLE_FIELDS))


def test_action_and_policy_round_trip() -> None:
    u = RNG.uniform(-1, 1, IMPEDANCE_SHAPE)
    n = STATE_DIM + N_PARAMS
    H = RNG.normal(size=(N_PHASES, n, n))
    action, policy = encode_action(3, u), encode_policy(5, H)
    assert _layout(action) == list(c.ACTION_DIMS) and _layout(policy) == list(c.POLICY_DIMS)
    for received in _through_the_wire(action):
        index, got = decode_action(received)
        assert index == 3
        np.testing.assert_array_equal(got, u)
    for received in _through_the_wire(policy):
        version, got = decode_policy(received)
        assert version == 5
        np.testing.assert_array_equal(got, H)


def test_transitions_from_samples_keep_the_sample_fields() -> None:
    from pice_tuner.samples import Sample

    pairs = [(2, Sample(2, np.array([0.1, -0.2]), np.array([1.0, 0.0, -1.0]), 0.5, np.array([0.3, 0.4])))]
    rows = Transitions.from_samples(pairs).rows()
    assert dict(zip(c.SAMPLE_FIELDS, rows[0], strict=True)) == {
        "phase": 2.0, "x0": 0.1, "x1": -0.2, "u_K": 1.0, "u_theta_e": 0.0, "u_C": -1.0, "g": 0.5,
        "x_next0": 0.3, "x_next1": 0.4}
    np.testing.assert_array_equal(Transitions.from_rows(rows).rows(), rows)


@pytest.mark.parametrize(("decode", "data", "reason"), [
    (decode_request, [1.0] * 11, "11 values"),
    (decode_request, [np.nan] + [0.0] * 9, "non-finite index, reset or state"),
    (decode_request, [0.5] + [0.0] * 9, "update index 0.5 is not an integer"),
    (decode_request, [0.0] * 10 + [7.0] + [0.0] * 8, "sample phase not in 0..3: [7.0]"),
    (decode_action, [0.0] * 12, "12 values, 13 finite needed"),
    (decode_action, [np.inf] + [0.0] * 12, "13 values, 13 finite needed"),
    (decode_action, [1.5] + [0.0] * 12, "update index 1.5 is not an integer"),
    (decode_policy, [0.0] * 100, "100 values, 101 finite needed"),
])
def test_a_message_without_the_layout_is_refused_with_the_reason(decode, data, reason) -> None:
    with pytest.raises(CodecError, match=re.escape(reason)):
        decode(Float64MultiArray(data=data))


def test_the_tuner_nodes_unpack_no_topic_by_position() -> None:
    """The node modules go through the codecs for these topics: none reads msg.data itself there."""
    for path in ("src/pice_tuner/pice_tuner/policy_server_node.py",):
        assert "msg.data" not in (ROOT / path).read_text(), path
    update_node = (ROOT / "src/pice_tuner/pice_tuner/update_node.py").read_text()
    for handler in ("_on_action", "_on_policy", "_send"):
        body = update_node.split(f"def {handler}(")[1].split("\n    def ")[0]
        assert "msg.data" not in body and "data[" not in body, handler
