"""Issue 21, point 2: the structured topics' codecs round-trip through rclpy serialisation and through rosbags.

Each topic with a codec in :mod:`kneesim_core.codecs` (the FSM state, the impedance, command and
bounds, the tuner topics, the DiagnosticArray topics) is encoded, serialised by rclpy (what DDS
carries) and by rosbags (what a bag holds, read back by the bag tools), and decoded again; a message
that does not have the layout is refused with a reason. The nodes use the same pair: no node module
indexes these topics' ``data`` by position.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from kneesim_core.codecs import (
    CODECS,
    STATUS_TOPICS,
    CodecError,
    FsmState,
    Transitions,
    decode_action,
    decode_bounds,
    decode_fsm_state,
    decode_impedance,
    decode_impedance_command,
    decode_policy,
    decode_request,
    decode_status,
    encode_action,
    encode_bounds,
    encode_fsm_state,
    encode_impedance,
    encode_impedance_command,
    encode_policy,
    encode_request,
    encode_status,
)
from kneesim_core.node_support import fsm_state_template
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


def _through_the_wire(msg, cls=Float64MultiArray, name="std_msgs/msg/Float64MultiArray"):
    """The message as rclpy delivers it, as rosbags reads it from a bag, and as rclpy reads what
    rosbags wrote (bags re-serialised by the bag tools)."""
    assert isinstance(msg, cls)
    wire = serialize_message(msg)
    yield deserialize_message(wire, cls)
    from_bag = TYPESTORE.deserialize_cdr(wire, name)
    yield from_bag
    yield deserialize_message(bytes(TYPESTORE.serialize_cdr(from_bag, name)), cls)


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


def test_fsm_state_round_trips_and_is_what_the_1khz_template_sends() -> None:
    state = FsmState(12.345, -0.2, 1.5, 712.0, -3.25, 2.0)
    msg = encode_fsm_state(state)
    assert _layout(msg) == [("field", len(c.FSM_STATE_FIELDS))]
    for received in _through_the_wire(msg):
        assert decode_fsm_state(received) == state
    # fsm_ic publishes and the update node reads the rows through the serialised template: what it
    # packs is the codec's message, and it reads the codec's message (not None: the layout is its own).
    template = fsm_state_template()
    assert decode_fsm_state(deserialize_message(template.pack(*state), Float64MultiArray)) == state
    assert _layout(deserialize_message(template.pack(*state), Float64MultiArray)) == _layout(msg)
    assert template.unpack(serialize_message(msg)) == tuple(state)
    assert FsmState._fields[0] == "t" and len(FsmState._fields) == len(c.FSM_STATE_FIELDS)


def test_impedance_command_and_bounds_round_trip() -> None:
    impedance = RNG.uniform(0, 5, IMPEDANCE_SHAPE)
    bounds = np.array([[0.0, -10.0, 0.0], [6.0, 70.0, 0.3]])
    for encode, decode, index in ((encode_impedance, decode_impedance, -1.0),
                                  (encode_impedance_command, decode_impedance_command, 42)):
        msg = encode(impedance, index)
        assert _layout(msg) == list(c.IMPEDANCE_DIMS) and len(msg.data) == impedance.size + 1
        for received in _through_the_wire(msg):
            got, got_index = decode(received)
            np.testing.assert_array_equal(got, impedance)
            assert got_index == index
    msg = encode_bounds(bounds)
    assert _layout(msg) == list(c.BOUNDS_DIMS)
    for received in _through_the_wire(msg):
        np.testing.assert_array_equal(decode_bounds(received), bounds)


@pytest.mark.parametrize("topic", STATUS_TOPICS, ids=lambda t: t.name)
def test_a_status_round_trips_on_every_diagnostic_array_topic(topic) -> None:
    assert topic.type == "diagnostic_msgs/msg/DiagnosticArray"
    msg = encode_status("fsm_ic/watchdog", "tripped", {"t": 0.1, "samples": 7, "state": "TRIPPED"},
                        Time(sec=3, nanosec=250), DiagnosticStatus.ERROR)
    for received in _through_the_wire(msg, DiagnosticArray, topic.type):
        status = decode_status(received)
        assert status.name == "fsm_ic/watchdog" and status.message == "tripped"
        assert status.level == 2 and status.stamp_ns == 3_000_000_250
        assert status.values == {"t": "0.1", "samples": "7", "state": "TRIPPED"}


def _statuses(*statuses) -> DiagnosticArray:
    return DiagnosticArray(status=list(statuses))


@pytest.mark.parametrize(("msg", "reason"), [
    (_statuses(), "0 statuses, 1 needed"),
    (_statuses(DiagnosticStatus(name="a"), DiagnosticStatus(name="b")), "2 statuses, 1 needed"),
    (_statuses(DiagnosticStatus(level=b"\x07")), "level 7 not one of [0, 1, 2, 3]"),
    (_statuses(DiagnosticStatus(values=[KeyValue(key="t"), KeyValue(key="t")])), "repeated key in ['t', 't']"),
])
def test_a_diagnostic_array_without_one_status_is_refused_with_the_reason(msg, reason) -> None:
    with pytest.raises(CodecError, match=re.escape(reason)):
        decode_status(msg)


@pytest.mark.parametrize(("decode", "data", "reason"), [
    (decode_fsm_state, [0.0] * 5, "5 values"),
    (decode_fsm_state, [np.nan] + [0.0] * 5, "time nan"),
    (decode_impedance, [1.0] * 12, "12 values, 13 finite needed"),
    (decode_impedance, [np.nan] + [1.0] * 12, "13 values, 13 finite needed"),
    (decode_impedance_command, [1.0, 2.0, 3.0], "expected 13 values (4x3 impedance + update index), got 3"),
    (decode_bounds, [0.0] * 5, "bounds must be (2, 3) finite values, got 5 values"),
    (decode_bounds, [np.inf] + [0.0] * 5, "bounds must be (2, 3) finite values, got 6 values"),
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


def test_a_command_with_a_bad_index_passes_the_codec_for_fsm_ic_to_refuse() -> None:
    """Only the size is the command codec's: fsm_ic refuses a NaN index with its own reason (index_problem)."""
    _, index = decode_impedance_command(Float64MultiArray(data=[1.0] * 12 + [np.nan]))
    assert np.isnan(index)


def _body(path: str, function: str) -> str:
    return (ROOT / path).read_text().split(f"def {function}(")[1].split("\n    def ")[0].split("\ndef ")[0]


def test_the_nodes_and_bag_tools_unpack_no_topic_by_position() -> None:
    """The node modules go through the codecs for these topics: none reads msg.data or a status itself there."""
    for path in ("src/pice_tuner/pice_tuner/policy_server_node.py", "src/kneesim/kneesim/ros_tools/bag_plot.py",
                 "src/knee_fsm_ic/knee_fsm_ic/fsm_node.py", "tests/graph_probe.py"):
        text = (ROOT / path).read_text()
        assert "msg.data[" not in text and "status[0]" not in text and "kv.key" not in text, path
    handlers = {"src/pice_tuner/pice_tuner/update_node.py": ("_on_action", "_on_policy", "_send",
                                                            "_on_impedance", "_on_bounds", "_on_state",
                                                            "_complete"),
                "src/knee_fsm_ic/knee_fsm_ic/fsm_node.py": ("_on_impedance_command", "_publish_impedance"),
                "src/kneesim/kneesim/ros_tools/bag_plot.py": ("walk_log_from_bag",)}
    for path, functions in handlers.items():
        for function in functions:
            body = _body(path, function)
            assert "msg.data" not in body and "data[" not in body and ".status" not in body, (path, function)


STRUCTURED = ("std_msgs/msg/Float64MultiArray", "diagnostic_msgs/msg/DiagnosticArray")


def test_every_structured_topic_of_the_contract_has_its_pair() -> None:
    """A topic whose message is a layout (a multi-array, a status list) is encoded and decoded by a pair,
    named in the README table; the standard messages (joint state, wrench, clock, phase name) are not."""
    structured = {t.name for t in c.TOPICS if t.type in STRUCTURED}
    assert set(CODECS) == structured
    for name, (encode, decode) in CODECS.items():
        assert encode.__name__.startswith("encode_") and decode.__name__.startswith("decode_"), name
        assert f"`{encode.__name__}` / `{decode.__name__}`" in c.markdown_table()
