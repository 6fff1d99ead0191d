"""What every node of the graph shares: parameters with descriptors, start-up and shutdown.

Node-side code (imports rclpy); the names, types and QoS come from
:mod:`kneesim_core.contract`.

A node's ``main`` is ``run_node(MyNode)``: it initialises rclpy with the
command line (``--ros-args --params-file FILE``), builds the node and spins it
on a :class:`~rclpy.executors.SingleThreadedExecutor` until SIGINT or SIGTERM
(``run_nodes``: several nodes in one process, on one executor).
A malformed parameter file, a parameter of the wrong type or out of its range,
or a bad configuration file is reported in one clear line on stderr and the
process exits with :data:`EXIT_BAD_PARAMETERS`, before anything is published.
"""

from __future__ import annotations

import ctypes
import functools
import gc
import math
import signal
import struct
import sys
import time
from array import array
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.callback_groups import CallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.exceptions import ParameterException, ParameterNotDeclaredException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore

from kneesim_core.codecs import encode_fsm_state, encode_status
from kneesim_core.codecs import multiarray as multiarray  # re-exported: the nodes' array messages
from kneesim_core.config import ConfigError
from kneesim_core.contract import (
    DIAGNOSTICS,
    FSM_STATE_FIELDS,
    JOINT_NAME,
    JOINT_STATE,
    PYLON_WRENCH,
    WRENCH_FRAME,
    Topic,
    msg_type,
    qos_profile,
)

EXIT_OK, EXIT_ERROR, EXIT_BAD_PARAMETERS = 0, 1, 2


class StartupError(Exception):
    """A node cannot start with the parameters or configuration it was given."""


@dataclass(frozen=True, slots=True)
class Param:
    """A node parameter: default, description, and a range or a set of choices.

    A ``default`` that is a type (``float``, ``int``, ``str``) makes the parameter
    required: it has no value of its own, and a node started without one is refused
    (:func:`declare`). ``read_only`` parameters are fixed at start-up (a runtime ``set_parameters``
    is refused with that reason); the others may be changed while running, within
    their range.
    """

    name: str
    default: Any
    description: str
    range: tuple[float, float] | None = None
    choices: tuple[str, ...] | None = None
    read_only: bool = True

    def descriptor(self) -> ParameterDescriptor:
        descriptor = ParameterDescriptor(description=self.description, read_only=self.read_only)
        if self.range is not None:
            low, high = self.range
            if self.default is int or (isinstance(self.default, int) and not isinstance(self.default, bool)):
                descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
            else:
                descriptor.floating_point_range = [FloatingPointRange(from_value=float(low),
                                                                      to_value=float(high))]
        if self.choices is not None:
            descriptor.additional_constraints = "one of " + ", ".join(self.choices)
        return descriptor


class GraphNode(Node):
    """A node of the graph: every refused parameter change is logged with its reason and counted.

    rclpy answers a ``set_parameters`` request that breaks a descriptor (type,
    range, read-only) or names an undeclared parameter without telling the
    node; here each refusal is also written to the node's log.
    """

    refused_parameters = 0

    def set_parameters_atomically(self, parameter_list: list[Any]) -> Any:
        names = ", ".join(f"{p.name}={p.value!r}" for p in parameter_list)
        try:
            result = super().set_parameters_atomically(parameter_list)
        except ParameterNotDeclaredException as error:
            self._refused(names, f"not declared: {error}")
            raise
        if not result.successful:
            self._refused(names, result.reason)
        return result

    def _refused(self, names: str, reason: str) -> None:
        self.refused_parameters += 1
        self.get_logger().warn(f"refused parameter change {names[:200]}: {reason} "
                               f"({self.refused_parameters} refused so far)")


# Garbage collection of a 1 kHz node (its ``gc`` parameter, applied by run_nodes once the
# nodes are built). A full collection traverses every tracked object, and after start-up
# (rclpy, pybullet, scipy, numpy) that took 76-445 ms inside the plant's loop
# (benchmarks/loop_profile.py), a stall in which the realtime plant publishes nothing (lost
# samples) and the lockstep one uses up most of its command timeout; gc.freeze() moves the
# start-up's objects out of the collector's reach, so a collection traverses only what the
# loop made (longest pause 0.9-13 ms at load 7-9).
GC_MODES = {"default": lambda: None, "freeze": gc.freeze}
GC_PARAM_NAME = "gc"


def gc_param(default: str = "freeze") -> Param:
    """The ``gc`` parameter of a loop node: what happens to the start-up's objects before the loop."""
    return Param(GC_PARAM_NAME, default, "garbage collection in the loop: freeze (gc.freeze() once the node "
                 "is built: collections leave the start-up's objects alone) or default (Python's, "
                 "unchanged)", choices=tuple(GC_MODES))


def _apply_gc_mode(nodes: Sequence[Node]) -> None:
    """The driver's (the last node's) ``gc`` mode, or the first that declares one."""
    declared = [node for node in nodes if node.has_parameter(GC_PARAM_NAME)]
    if declared:
        GC_MODES[(nodes[-1] if nodes[-1] in declared else declared[0]).get_parameter(GC_PARAM_NAME).value]()


_REQUIRED_TYPES = {float: Parameter.Type.DOUBLE, int: Parameter.Type.INTEGER, str: Parameter.Type.STRING}


def declare(node: Node, params: Iterable[Param]) -> dict[str, Any]:
    """Declare ``params`` on ``node`` and return their values (YAML overrides applied).

    Raises
    ------
    StartupError
        If a value from the parameter file is of the wrong type, out of range or
        not one of the choices, or a required parameter is not set; the message
        names the parameter.
    """
    values = {}
    for param in params:
        required = isinstance(param.default, type)
        initial = _REQUIRED_TYPES[param.default] if required else param.default
        try:
            value = node.declare_parameter(param.name, initial, param.descriptor()).value
        except ParameterException as error:
            raise StartupError(f"parameter {param.name}: {error}") from None
        if required and value is None:
            raise StartupError(f"parameter {param.name}: required, not set ({param.description})")
        if param.choices is not None and value not in param.choices:
            raise StartupError(f"parameter {param.name}: {value!r} is not one of {', '.join(param.choices)}")
        values[param.name] = value
    return values


# Per-sample topics go without rclpy's default QoS-event handlers: each is one more
# waitable that every wait of the executor walks, 1000 times a second. Their QoS
# comes from this contract on both ends, so an incompatible-QoS warning cannot arise.
def publisher(node: Node, topic: Topic) -> Any:
    events = PublisherEventCallbacks(use_default_callbacks=topic.rate != "sample")
    return node.create_publisher(msg_type(topic.type), topic.name, qos_profile(topic.qos),
                                 event_callbacks=events)


def subscription(node: Node, topic: Topic, callback: Callable[[Any], None]) -> Any:
    """A subscription of ``topic`` with the contract's type and QoS.

    A :class:`Guarded` callback's subscription is left out of the executor's
    wait set (a callback group that never executes): only :class:`HotTopics`
    takes its messages, with the publisher's GID that the guard checks.
    """
    events = SubscriptionEventCallbacks(use_default_callbacks=topic.rate != "sample")
    group = _HOT_ONLY if isinstance(callback, Guarded) else None
    return node.create_subscription(msg_type(topic.type), topic.name, callback, qos_profile(topic.qos),
                                    event_callbacks=events, callback_group=group)


class _HotOnlyGroup(CallbackGroup):
    """A callback group the executor never runs: its subscriptions are taken by HotTopics alone."""

    def can_execute(self, entity: Any) -> bool:
        return False

    def beginning_execution(self, entity: Any) -> bool:
        return False

    def ending_execution(self, entity: Any) -> None:
        pass


_HOT_ONLY = _HotOnlyGroup()


# -- taking a message with its publisher's GID -----------------------------------------------------
# rclpy 7.1's take_message returns the message info without the publisher's GID (source and
# reception timestamps, sequence numbers only); rcl_take_serialized_message fills the whole
# rmw_message_info_t. It is called through ctypes on the rcl_subscription_t that rclpy's
# subscription handle points to, in the librcl rclpy itself has loaded.

class _Allocator(ctypes.Structure):
    _fields_ = [("allocate", ctypes.c_void_p), ("deallocate", ctypes.c_void_p), ("reallocate", ctypes.c_void_p),
                ("zero_allocate", ctypes.c_void_p), ("state", ctypes.c_void_p)]


class _SerializedMessage(ctypes.Structure):  # rcutils_uint8_array_t
    _fields_ = [("buffer", ctypes.POINTER(ctypes.c_uint8)), ("buffer_length", ctypes.c_size_t),
                ("buffer_capacity", ctypes.c_size_t), ("allocator", _Allocator)]


class _Gid(ctypes.Structure):  # rmw_gid_t (Jazzy: 16 bytes of data)
    _fields_ = [("implementation_identifier", ctypes.c_char_p), ("data", ctypes.c_uint8 * 16)]


class _MessageInfo(ctypes.Structure):  # rmw_message_info_t
    _fields_ = [("source_timestamp", ctypes.c_int64), ("received_timestamp", ctypes.c_int64),
                ("publication_sequence_number", ctypes.c_uint64),
                ("reception_sequence_number", ctypes.c_uint64),
                ("publisher_gid", _Gid), ("from_intra_process", ctypes.c_bool)]


RCL_RET_OK = 0


@functools.cache
def _loaded_library(name: str) -> ctypes.CDLL:
    """The shared library ``name`` (``librcl.so``) as this process has loaded it (through rclpy)."""
    with open("/proc/self/maps") as maps:
        for line in maps:
            path = line.rstrip().rsplit(" ", 1)[-1]
            if path.endswith("/" + name):
                return ctypes.CDLL(path)
    return ctypes.CDLL(name)


class GidTake:
    """Takes one subscription's messages serialised, with the GID of the publisher of each.

    Parameters
    ----------
    subscription : Subscription
        An rclpy subscription; its messages are taken from its rcl handle.
    """

    def __init__(self, subscription: Any) -> None:
        rcl, rcutils = _loaded_library("librcl.so"), _loaded_library("librcutils.so")
        rcutils.rcutils_get_default_allocator.restype = _Allocator
        rcutils.rcutils_uint8_array_init.argtypes = [ctypes.POINTER(_SerializedMessage), ctypes.c_size_t,
                                                     ctypes.POINTER(_Allocator)]
        rcl.rcl_take_serialized_message.argtypes = [ctypes.c_void_p, ctypes.POINTER(_SerializedMessage),
                                                    ctypes.POINTER(_MessageInfo), ctypes.c_void_p]
        self._allocator = rcutils.rcutils_get_default_allocator()
        self._message = _SerializedMessage()
        if rcutils.rcutils_uint8_array_init(ctypes.byref(self._message), 512, ctypes.byref(self._allocator)):
            raise MemoryError("rcutils_uint8_array_init failed")
        self._info = _MessageInfo()
        self._take = functools.partial(rcl.rcl_take_serialized_message, subscription.handle.pointer,
                                       ctypes.byref(self._message), ctypes.byref(self._info), None)

    def take(self) -> tuple[bytes, bytes, int] | None:
        """``(serialised message, publisher GID, source timestamp [ns])`` of the next message, or None."""
        if self._take() != RCL_RET_OK:
            return None
        message, info = self._message, self._info
        return (ctypes.string_at(message.buffer, message.buffer_length), bytes(info.publisher_gid.data),
                info.source_timestamp)


class SenderGuard:
    """Accepts a topic's messages only from the publishers of one node, and reports any other publisher.

    A publisher is known by its GID; which node owns it is read from the ROS
    graph (``get_publishers_info_by_topic``) when a GID is first seen and kept.
    A GID the graph does not know yet (the node names come with discovery, which
    can lag a publisher's first messages by a few ms) is looked up again:
    :class:`HotTopics` holds its messages (up to ``UNKNOWN_HOLD``, for at most
    ``UNKNOWN_WAIT_S``) and delivers or refuses them once it is known. Every other publisher on
    the topic (another node's) is reported
    once through ``on_foreign``, when its first message comes or when
    :meth:`check_graph` (called with each /diagnostics) sees it.

    The node name is what the graph says: a rogue node can take the expected
    name; only DDS Security (SROS2, see the README) authenticates it. What the
    guard can do without it, it does: one publisher of the expected name is in
    use at a time (the first to send), and another of that name is refused and
    reported, with two exceptions:

    * **a successor**: a publisher that first appeared (in the graph or by a message)
      after the one in use last sent, once that one has been silent for
      ``HANDOVER_S``: a node restarted after a SIGKILL is one (it comes back after
      about 1.6 s). A publisher that was already there while the one in use spoke is
      never its successor, however long the one in use is then silent (a controller
      starved of samples under load stops sending for a second or more);
    * **an earlier one back**: a publisher that was in use before the one in use now
      takes over again when it speaks, and the later one is refused from then on: a
      successor that came up while the first was only starved gives way to it.

    Parameters
    ----------
    node : Node
        The subscribing node (its graph view).
    topic : Topic
        The guarded topic.
    expected_node : str
        Name of the only node whose publishers are accepted ('' = any publisher).
    on_foreign : callable
        ``on_foreign(message)`` reports a foreign publisher (a fault on /knee/fault).
    """

    _KEEP = 256  # GIDs remembered; beyond, the table is rebuilt from the graph
    HANDOVER_S = 0.5  # silence of the publisher in use before another of its node's name takes over [s]

    def __init__(self, node: Node, topic: Topic, expected_node: str, on_foreign: Callable[[str], None]) -> None:
        self._node = node
        self.topic = topic
        self.expected_node = expected_node
        self._on_foreign = on_foreign
        self._verdicts: dict[bytes, bool] = {}
        self._reported: set[bytes] = set()
        self.refused = 0
        self.foreign_publishers = 0
        self._in_use: bytes | None = None  # GID of the expected node's publisher in use ...
        self._in_use_at = 0.0  # ... and when it last sent [s, monotonic]
        self._first_seen: dict[bytes, float] = {}  # publishers of the expected name: first seen [s, monotonic]
        self._use_order: dict[bytes, int] = {}  # publishers once in use: in which order they came into use
        # When the message being delivered was published [ns since the epoch, the publisher's clock]:
        # a latched topic's history is older than the subscriber.
        self.source_ns = 0

    def accepts(self, gid: bytes) -> bool | None:
        """True if publisher ``gid`` is the expected node's, False (counted) if not, None if the graph
        does not know it yet."""
        verdict = self._verdicts.get(gid)
        if verdict is None:
            verdict = self._look_up(gid)
        if verdict and self.expected_node:
            verdict = self._in_use_by(gid)
        if verdict is False:
            self.refused += 1
        return verdict

    def _look_up(self, gid: bytes) -> bool | None:
        if len(self._verdicts) >= self._KEEP:
            self._verdicts.clear()
        for info in self._node.get_publishers_info_by_topic(self.topic.name):
            if bytes(info.endpoint_gid)[:len(gid)] == gid:
                if info.node_name == UNKNOWN_NODE_NAME:
                    return None
                ok = not self.expected_node or info.node_name == self.expected_node
                self._verdicts[gid] = ok
                if ok:
                    self._seen(gid)
                else:
                    self._report(gid, info)
                return ok
        return None

    def _seen(self, gid: bytes) -> None:
        """Note when publisher ``gid`` of the expected name was first seen."""
        if gid not in self._first_seen:
            if len(self._first_seen) >= self._KEEP:  # keep the ones that have been in use
                self._first_seen = {k: v for k, v in self._first_seen.items() if k in self._use_order}
            self._first_seen[gid] = time.monotonic()

    def _in_use_by(self, gid: bytes) -> bool:
        """Whether ``gid``, a publisher of the expected node's name, is (now) the one in use."""
        now = time.monotonic()
        in_use = self._in_use
        if in_use is not None and gid != in_use:
            earlier = self._use_order.get(gid, len(self._use_order)) < self._use_order[in_use]
            successor = (now - self._in_use_at >= self.HANDOVER_S
                         and self._first_seen.get(gid, now) > self._in_use_at)
            if earlier:
                self._report_once(in_use, f"second publisher on {self.topic.name}: gid {gid.hex()} of "
                                  f"{self.expected_node}, in use before, speaks again; gid {in_use.hex()}, "
                                  f"which took over during its silence, is refused from now on")
            elif not successor:
                if gid not in self._reported:  # the message is built once, not for every refused command
                    self._report_once(gid, f"second publisher on {self.topic.name}: another node named "
                                      f"{self.expected_node} (gid {gid.hex()}) while gid {in_use.hex()} "
                                      f"is in use; only the one in use, or one that appears after it has "
                                      f"been silent for {self.HANDOVER_S} s, is accepted")
                return False
        if gid != in_use:
            self._use_order.setdefault(gid, len(self._use_order))
        self._in_use, self._in_use_at = gid, now
        return True

    def check_graph(self) -> None:
        """Report every publisher of the topic that is not the expected node's.

        Two endpoints of the expected node are not reported: a node restarted
        after a SIGKILL shows beside its dead predecessor until the latter's
        discovery lease runs out. When each of them first appeared is noted: only
        one that appeared after the one in use last sent can succeed it.
        """
        if not self.expected_node:
            return
        for info in self._node.get_publishers_info_by_topic(self.topic.name):
            if info.node_name == self.expected_node:
                self._seen(bytes(info.endpoint_gid)[:16])
            elif info.node_name != UNKNOWN_NODE_NAME:
                self._report(bytes(info.endpoint_gid)[:16], info)

    def _report(self, gid: bytes, info: Any) -> None:
        who = f"{info.node_namespace.rstrip('/')}/{info.node_name}"
        self._report_once(gid, f"second publisher on {self.topic.name}: node {who} (gid {gid.hex()}); only "
                          f"{self.expected_node}'s messages are accepted")

    def _report_once(self, gid: bytes, message: str) -> None:
        """Count and report publisher ``gid`` the first time it is refused."""
        if gid in self._reported:
            return
        self._reported.add(gid)
        self.foreign_publishers += 1
        self._on_foreign(message)


UNKNOWN_HOLD = 1000  # messages of not-yet-known publishers held by HotTopics ...
UNKNOWN_WAIT_S = 2.0  # ... at most this long [s] ...
UNKNOWN_RETRY_S = 0.002  # ... looking their publisher up again this often [s]
# What the graph calls the node of an endpoint discovered before its participant's node
# list (ros_discovery_info) arrived: not yet known, not foreign.
UNKNOWN_NODE_NAME = "_NODE_NAME_UNKNOWN_"
NS_PER_S = 1_000_000_000
MAX_INDEX = 2**31 - 1  # update indices and versions are int32-sized on every topic that carries one


def stamp_problem(sec: int, nanosec: int) -> str | None:
    """Why a header stamp is no sample time (negative, or nanosec beyond a second), or None if it is one."""
    if sec < 0:
        return f"stamp sec {sec} < 0"
    if nanosec >= NS_PER_S:
        return f"stamp nanosec {nanosec} >= 1e9"
    return None


def index_problem(value: float, name: str = "update index", low: int = 0) -> str | None:
    """Why ``value`` is not an integer index in ``low .. MAX_INDEX`` (NaN, inf, a fraction), or None."""
    if not math.isfinite(value) or value != round(value) or not low <= value <= MAX_INDEX:
        return f"{name} {value!r} is not an integer in {low}..{MAX_INDEX}"
    return None


class Rejections:
    """Counts the input messages a node rejects, logs them and reports them on /knee/fault.

    Each kind of rejection (``"torque_command"``, ``"sample"``, ...) is logged
    and reported at its first occurrence and then at most once per
    ``period_s`` of wall time, with the count so far: a flood of bad messages
    costs a counter increment each, not a log line or a fault message.

    Parameters
    ----------
    node : Node
        Logs the rejections.
    report : callable
        ``report(kind, message)`` publishes the fault (the node's /knee/fault publisher).
    period_s : float
        Shortest wall time between two reports of one kind [s].
    """

    def __init__(self, node: Node, report: Callable[[str, str], None], period_s: float = 1.0) -> None:
        self._node = node
        self._report = report
        self._period_s = period_s
        self.counts: dict[str, int] = {}
        self._reported_at: dict[str, float] = {}

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def __call__(self, kind: str, message: str) -> None:
        count = self.counts[kind] = self.counts.get(kind, 0) + 1
        now = time.monotonic()
        if now - self._reported_at.get(kind, -math.inf) < self._period_s:
            return
        self._reported_at[kind] = now
        text = f"rejected {kind.replace('_', ' ')}: {message} ({count} rejected so far)"
        self._node.get_logger().warn(text)
        self._report(f"rejected_{kind}", text)


@dataclass(frozen=True, slots=True)
class Guarded:
    """A subscription callback whose messages are accepted only from the publisher ``guard`` expects.

    ``callback`` is a :class:`Decoded` or a plain message callback. Pass it to
    :func:`subscription`; :class:`HotTopics` takes the messages with their
    publisher's GID and drops (counted in ``guard.refused``) those of any other.
    """

    guard: SenderGuard
    callback: Any

    def __call__(self, msg: Any) -> None:
        """Taken without its publisher's GID (by an executor): it cannot be checked, so it is refused."""
        self.guard.refused += 1


# Private rclpy API, on purpose: rclpy (Jazzy) offers no public wait set without an executor
# (rclpy_implementation.WaitSet), no public take of a serialised message outside an executor
# callback (Subscription.handle.take_message(type, raw)), and no publisher GID with a message
# (GidTake's rcl call). The public route, an executor, costs more per message than the control step
# (see below). tests/test_rclpy_private_api.py exercises each of these calls as used here and fails
# when an rclpy release changes one.
class HotTopics:
    """Wait for and take messages of a few high-rate subscriptions without the executor.

    An rclpy executor rebuilds its wait set from every entity of the node
    (parameter services, clock, events) on each ``spin_once`` and wraps each
    callback in a task: about 0.15 ms per message here, more than the whole
    control step. At 1 kHz lockstep the subscriptions are therefore taken
    through one reused wait set holding only them; the executor is left with
    the parameter services and timers, and the node spins it between samples
    (:func:`spin_hot`).

    Parameters
    ----------
    node : Node
        Owner of the subscriptions.
    subscriptions : sequence of Subscription
        Created with :func:`subscription`; their callbacks are called here. A
        :class:`Decoded` callback gets its messages' values, read from the
        serialised message without building a message object.
    """

    def __init__(self, node: Node, subscriptions: Sequence[Any]) -> None:
        self._subs = [(sub.handle, sub.msg_type, sub.callback) for sub in subscriptions]
        self._gid_takes = {sub.handle.pointer: GidTake(sub) for sub in subscriptions
                           if isinstance(sub.callback, Guarded)}
        # Messages of publishers the graph does not know yet: (taken at, data, gid, type, callback, source ns).
        self._unknown: deque = deque()
        self._held: set[bytes] = set()  # the publishers of those
        self._looked_up_at = 0.0
        self._wait_set = rclpy_implementation.WaitSet(len(self._subs), 0, 0, 0, 0, 0, node.context.handle)

    def spin_once(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` [s]; call the callback of every message taken. True if any was."""
        wait_set = self._wait_set
        wait_set.clear_entities()
        for handle, _, _ in self._subs:
            wait_set.add_subscription(handle)
        if self._unknown:
            self._retry_unknown()
            timeout_s = min(timeout_s, UNKNOWN_RETRY_S)
        wait_set.wait(int(timeout_s * 1e9))
        ready = wait_set.get_ready_entities("subscription")
        if not ready:
            return False
        for handle, kind, callback in self._subs:
            if handle.pointer in ready:
                if isinstance(callback, Guarded):
                    self._take_guarded(self._gid_takes[handle.pointer], kind, callback)
                    continue
                if isinstance(callback, Decoded):
                    taken = handle.take_message(kind, True)
                    argument = None if taken is None else callback.decode(taken[0], kind)
                    call = callback.on_values
                else:
                    taken = handle.take_message(kind, False)
                    argument, call = None if taken is None else taken[0], callback
                if argument is not None:
                    call(argument)
        return True

    def _take_guarded(self, taker: GidTake, kind: type, guarded: Guarded) -> None:
        taken = taker.take()
        if taken is None:
            return
        data, gid, source_ns = taken
        # A publisher with messages held keeps its order: its new ones wait behind them.
        verdict = None if gid in self._held else guarded.guard.accepts(gid)
        if verdict is None:
            if len(self._unknown) >= UNKNOWN_HOLD:
                self._unknown.popleft()[4].guard.refused += 1
            self._unknown.append((time.monotonic(), data, gid, kind, guarded, source_ns))
            self._held.add(gid)
        elif verdict:
            guarded.guard.source_ns = source_ns
            self._deliver(data, kind, guarded.callback)

    def _retry_unknown(self) -> None:
        """Deliver or refuse the held messages whose publisher the graph knows now, each in its order."""
        now = time.monotonic()
        if now - self._looked_up_at < UNKNOWN_RETRY_S:
            return
        self._looked_up_at = now
        verdicts: dict[bytes, bool | None] = {}
        still = deque()
        for item in self._unknown:
            taken_at, data, gid, kind, guarded, source_ns = item
            if gid not in verdicts:
                verdicts[gid] = guarded.guard.accepts(gid)  # counts this message if refused ...
            elif verdicts[gid] is False:
                guarded.guard.refused += 1  # ... and each further one of that publisher held with it
            verdict = verdicts[gid]
            if verdict is None and now - taken_at < UNKNOWN_WAIT_S:
                still.append(item)
            elif verdict:
                guarded.guard.source_ns = source_ns
                self._deliver(data, kind, guarded.callback)
            elif verdict is None:
                guarded.guard.refused += 1  # never showed up in the graph
        self._unknown = still
        self._held = {item[2] for item in still}

    @staticmethod
    def _deliver(data: bytes, kind: type, callback: Any) -> None:
        if isinstance(callback, Decoded):
            callback.on_values(callback.decode(data, kind))
        else:
            callback(deserialize_message(data, kind))


def spin_hot(node: Node, executor: Any, done: Callable[[], bool] = lambda: False,
             service_every: int = 100, idle_s: float = 0.05, service_period_s: float = 0.05) -> None:
    """Spin ``node``: every subscription through :class:`HotTopics`, the executor in between.

    The executor (parameter services, timers) gets one ``spin_once`` after every
    ``service_every`` messages, at least every ``service_period_s`` [s] of wall
    time (at a low message rate ``service_every`` messages take long, and one
    ``spin_once`` serves one timer or request only, so timers alone would starve
    the parameter services), and whenever nothing arrived for ``idle_s`` [s].
    Returns when ``done()`` is true or rclpy is shut down (SIGINT, SIGTERM).
    """
    hot = HotTopics(node, list(node.subscriptions))
    taken = 0
    turn = time.perf_counter()
    while rclpy.ok() and not done():
        if hot.spin_once(idle_s):
            taken += 1
            if taken % service_every and time.perf_counter() - turn < service_period_s:
                continue
        executor.spin_once(timeout_sec=0.0)
        turn = time.perf_counter()


def _deserialises(data: bytes, cls: type) -> bool:
    try:
        deserialize_message(data, cls)
    except RuntimeError:  # rclpy's RMWError: the buffer ends inside the message
        return False
    return True


@functools.cache
def _typestore() -> Any:
    return get_typestore(Stores.ROS2_JAZZY)


class CdrTemplate:
    """A message's serialised (CDR) form, whose few changing numbers are written per publish and read per take.

    Publishing a message object makes rclpy convert it to C and serialise it,
    every time: here that is about half of what publishing a JointState to one
    reader costs (``benchmarks/publish_cost.py``). The 1 kHz loop's messages keep
    their strings and sequence lengths; only their numbers change, so their CDR
    layout is fixed. This serialises the message once, with rclpy, holding a
    distinct sentinel in each changing field; where a sentinel's bytes sit is
    that field's offset. :meth:`pack` writes new values there, and the result is
    what a typed publish sends for the message holding them: the same bytes but
    for CDR's alignment padding, which readers skip (and which the serialiser
    leaves uninitialised). :meth:`unpack` reads the fields back from a received
    message of the same layout, in place of rclpy's deserialisation (over 20 us
    a message here), and says when a message's layout differs.
    ``publisher.publish(template.pack(...))`` sends it as a serialised message,
    which every subscriber, typed or raw, receives as usual.

    Parameters
    ----------
    message : ROS message
        Holds the fixed content (frame_id, names, sequence lengths). ``fill`` sets
        its changing fields, so it is left holding the sentinels.
    fill : callable
        ``fill(message, values)`` sets the changing fields from the tuple ``values``.
    formats : str
        One :mod:`struct` code per changing field, in ``fill``'s order: ``i``
        (int32), ``I`` (uint32) or ``d`` (float64).

    Raises
    ------
    ValueError
        If a field's sentinel is not found exactly once in the serialised message
        (``fill`` did not set it, or the format does not match the field's type).
    """

    _SENTINEL_INT, _SENTINEL_FLOAT = 0x5EED0000, 1.2345678901234567e-200

    def __init__(self, message: Any, fill: Callable[[Any, tuple], None], formats: str) -> None:
        sentinels = tuple(self._SENTINEL_INT + k if code in "iI" else self._SENTINEL_FLOAT * (k + 1)
                          for k, code in enumerate(formats))
        fill(message, sentinels)
        data = serialize_message(message)
        # serialize_message sizes its buffer by an upper bound: a JointState with empty
        # position and velocity comes out 8 bytes longer than the message, which a strict
        # reader (rosbags) refuses. The message ends where the shortest prefix that
        # deserialises ends.
        cls = type(message)
        while len(data) > 4 and _deserialises(data[:-1], cls):
            data = data[:-1]
        order = "<" if data[1] == 1 else ">"  # encapsulation header: 0x0001 is little-endian CDR
        self._fields = []
        for code, sentinel in zip(formats, sentinels, strict=True):
            field = struct.Struct(order + code)
            pattern = field.pack(sentinel)
            offset = data.find(pattern)
            if offset < 0 or data.find(pattern, offset + 1) >= 0:
                raise ValueError(f"{type(message).__name__}: field {len(self._fields)} ({code!r}) "
                                 "is not set by fill, or set more than once")
            self._fields.append((field.pack_into, offset))
        self._buffer = bytearray(data)
        self._reader = self._make_reader(order, formats, message, data)

    def _make_reader(self, order: str, formats: str, message: Any, data: bytes) -> tuple:
        """What :meth:`unpack` needs: the fixed bytes it checks, and one struct for every field."""
        spans = sorted((offset, offset + struct.calcsize(order + code), k)
                       for k, (code, (_, offset)) in enumerate(zip(formats, self._fields, strict=True)))
        in_field = set().union(*(range(start, end) for start, end, _ in spans))
        # The bytes that carry the fixed content are those whose change changes the message;
        # the others are alignment padding (and encapsulation options). rosbags judges that:
        # it raises where rclpy's C deserialiser would print to stderr, and its serialiser
        # writes the padding as zeros, so two messages are the same if its bytes are.
        store = _typestore()
        typename = f"{type(message).__module__.split('.')[0]}/msg/{type(message).__name__}"

        def canonical(raw: bytes) -> bytes | None:
            try:
                return store.serialize_cdr(store.deserialize_cdr(raw, typename), typename)
            except (SerdeError, ValueError, struct.error):  # a changed length, string or header
                return None

        reference = canonical(data)
        carries = []
        for i in range(len(data)):
            if i in in_field:
                continue
            changed = bytearray(data)
            changed[i] ^= 0xFF
            if canonical(bytes(changed)) != reference:
                carries.append(i)
        runs: list[list[int]] = []
        for i in carries:
            if runs and runs[-1][1] == i:
                runs[-1][1] = i + 1
            else:
                runs.append([i, i + 1])
        fixed = tuple((start, end, data[start:end]) for start, end in runs)
        layout, position = order, spans[0][0]
        for start, end, k in spans:
            layout += f"{start - position}x{formats[k]}" if start > position else formats[k]
            position = end
        order_of_fill = tuple(k for _, _, k in spans)
        reorder = None if order_of_fill == tuple(range(len(spans))) else order_of_fill
        return len(data), fixed, struct.Struct(layout).unpack_from, spans[0][0], reorder

    def pack(self, *values: float) -> bytes:
        """The serialised message holding ``values``, in ``fill``'s order."""
        buffer = self._buffer
        for (pack_into, offset), value in zip(self._fields, values, strict=True):
            pack_into(buffer, offset, value)
        return bytes(buffer)

    def unpack(self, data: bytes) -> tuple | None:
        """The changing fields' values in ``data``, in ``fill``'s order; None if its layout differs.

        A message has this template's layout if it has its length and its fixed
        content (strings, sequence lengths; padding aside). Then its values are
        what rclpy's deserialisation would give.
        """
        size, fixed, unpack_from, first, reorder = self._reader
        if len(data) != size:
            return None
        for start, end, content in fixed:
            if data[start:end] != content:
                return None
        values = unpack_from(data, first)
        if reorder is not None:  # the fields lie in another order than fill's
            values = tuple(v for _, v in sorted(zip(reorder, values, strict=True)))
        return values


@dataclass(frozen=True, slots=True)
class Decoded:
    """A subscription callback that takes a tuple of the message's values, not the message.

    Pass it as the callback of :func:`subscription`. :class:`HotTopics` then
    takes that subscription's messages serialised and reads them with
    ``template.unpack``; a message of another layout (another publisher's, a
    malformed one) is deserialised by rclpy and read by ``values_of``, which
    must give the same values (or mark the message as unusable, e.g. with NaN).
    Called with a message object (by an executor), it reads it with ``values_of``.
    """

    template: CdrTemplate
    values_of: Callable[[Any], tuple]
    on_values: Callable[[tuple], None]

    def __call__(self, msg: Any) -> None:
        self.on_values(self.values_of(msg))

    def decode(self, data: bytes, msg_class: type) -> tuple:
        """The values of the serialised message ``data`` (RuntimeError if rclpy cannot read it)."""
        values = self.template.unpack(data)
        return self.values_of(deserialize_message(data, msg_class)) if values is None else values


def joint_state_template(*fields: str) -> CdrTemplate:
    """The contract's one-joint JointState as a :class:`CdrTemplate`: ``pack(sec, nanosec, *values)``.

    ``fields`` name the sequences that carry a value, in ``values``' order
    (``"position"``, ``"velocity"``, ``"effort"``); the others stay empty.
    """

    def fill(msg: Any, values: tuple) -> None:
        msg.header.stamp.sec, msg.header.stamp.nanosec = values[:2]
        for field, value in zip(fields, values[2:], strict=True):
            setattr(msg, field, array("d", (value,)))

    return CdrTemplate(msg_type(JOINT_STATE.type)(name=[JOINT_NAME]), fill, "iI" + "d" * len(fields))


def pylon_wrench_template() -> CdrTemplate:
    """The contract's pylon wrench as a :class:`CdrTemplate`: ``pack(sec, nanosec, axial_load)``."""

    def fill(msg: Any, values: tuple) -> None:
        msg.header.stamp.sec, msg.header.stamp.nanosec, msg.wrench.force.z = values

    wrench = msg_type(PYLON_WRENCH.type)()
    wrench.header.frame_id = WRENCH_FRAME
    return CdrTemplate(wrench, fill, "iId")


def fsm_state_template() -> CdrTemplate:
    """The contract's /knee/fsm/state row as a :class:`CdrTemplate`: ``pack(*row)``, one value a field."""

    def fill(msg: Any, values: tuple) -> None:
        msg.data = array("d", values)

    width = len(FSM_STATE_FIELDS)
    return CdrTemplate(encode_fsm_state([0.0] * width), fill, "d" * width)


class Diagnostics:
    """Publishes a node's health on ``/diagnostics`` every ``period_s`` of wall (steady) time.

    The timer runs on the steady clock, not on ``/clock``: health must still be
    reported when the simulation is paused or gone. It fires from the node's
    executor, which :func:`spin_hot` and the plant's loop turn between samples.
    The stamps are the graph's one clock: the node's ROS clock (sim time, since
    every node but the plant runs with ``use_sim_time``), or ``stamp`` for the
    plant, which is the sim-time source.

    Parameters
    ----------
    node : Node
        The node reported; its name is the status name.
    status : callable
        Returns ``(level, message, values)`` for one DiagnosticStatus; ``values``
        may use :meth:`rate` for counters turned into rates.
    period_s : float
        Publication period [s].
    stamp : callable, optional
        Returns the header stamp (builtin_interfaces/Time); default: the node's clock.
    """

    def __init__(self, node: Node, status: Callable[[], tuple[bytes, str, dict[str, Any]]],
                 period_s: float = 1.0, stamp: Callable[[], Any] | None = None) -> None:
        self._node = node
        self._stamp = stamp if stamp is not None else lambda: node.get_clock().now().to_msg()
        self._status = status
        self._publisher = publisher(node, DIAGNOSTICS)
        self._last: dict[str, tuple[float, float]] = {}
        self.published = 0
        self._timer = node.create_timer(period_s, self.publish, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def rate(self, key: str, count: float) -> float:
        """Rate [1/s] of the counter ``key`` since the previous call with that key (nan at the first)."""
        now = time.monotonic()
        previous = self._last.get(key)
        self._last[key] = (now, count)
        if previous is None or now <= previous[0]:
            return float("nan")
        return (count - previous[1]) / (now - previous[0])

    def publish(self) -> None:
        level, message, values = self._status()
        self._publisher.publish(encode_status(self._node.get_name(), message, values, self._stamp(), level))
        self.published += 1


def run_node(name: str, factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """Initialise rclpy, build the node, spin it (or its ``run(executor)``) and shut down.

    Returns the process exit code: 0 after a clean shutdown (SIGINT, SIGTERM or
    the node's own end), :data:`EXIT_BAD_PARAMETERS` when it cannot start with
    its parameters, :data:`EXIT_ERROR` when its ``run`` reports a failure.
    """
    return run_nodes(name, [factory], args)


def run_nodes(name: str, factories: Sequence[Callable[[], Node]], args: list[str] | None = None) -> int:
    """:func:`run_node` for several nodes in one process, on one executor (``kneesim launch --compose``).

    Each node keeps its name, parameters (node-specific ``-p node:name:=value``
    and its parameter file's section) and topics. The last node drives:
    it is given the others (``drive(others)``: their subscriptions join its
    loop) and its ``run(executor)`` is the process's; the executor serves
    every node's parameter services and timers. Once the nodes are built, before the
    driver runs, the ``gc`` parameter (:func:`gc_param`; the driver's where it has one) is
    applied to the process.
    Returns the exit code as :func:`run_node`.
    """
    args = sys.argv if args is None else args
    # rclpy's signal handler shuts the context down, then calls Python's. Python's default
    # would raise KeyboardInterrupt wherever the interpreter is, and inside rclpy's message
    # conversion that surfaces as an uncaught RuntimeError ("Unable to convert call argument")
    # and exit code 1. The shutdown alone ends the spin cleanly.
    signal.signal(signal.SIGINT, lambda signum, frame: None)
    try:
        rclpy.init(args=args)
    except Exception as error:  # rcl reports a malformed --params-file as RCLError
        first = str(error).splitlines()[0]
        print(f"[{name}] cannot start: bad ROS arguments or parameter file: {first}", file=sys.stderr)
        return EXIT_BAD_PARAMETERS
    nodes: list[Node] = []
    code = EXIT_OK
    try:
        for factory in factories:
            nodes.append(factory())
        executor = SingleThreadedExecutor()
        for node in nodes:
            executor.add_node(node)
        *driven, driver = nodes
        if driven:
            driver.drive(driven)
        _apply_gc_mode(nodes)
        run = getattr(driver, "run", None)
        if run is not None:
            code = run(executor)
        else:
            executor.spin()
    except (StartupError, ConfigError) as error:
        print(f"[{name}] cannot start: {error}", file=sys.stderr)
        code = EXIT_BAD_PARAMETERS
    except ExternalShutdownException:
        code = EXIT_OK
    except rclpy_implementation.RCLError:
        if rclpy.ok():
            raise
        code = EXIT_OK  # SIGINT/SIGTERM shut the context down while waiting
    finally:
        for node in reversed(nodes):
            close = getattr(node, "close", None)
            if close is not None:
                close()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return code
