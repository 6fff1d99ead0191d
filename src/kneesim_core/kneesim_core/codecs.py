"""Encode/decode pairs of the graph's structured topics, beside their contract entries.

The layouts are those of :mod:`kneesim_core.contract` (``FSM_STATE_FIELDS``, ``IMPEDANCE_DIMS``,
``BOUNDS_DIMS``, ``STATE_DIMS``, ``SAMPLE_FIELDS``, ``ACTION_DIMS``, ``POLICY_DIMS``); the
publisher encodes and the subscriber decodes with the pair of the topic, so no node, bag tool
or test packs or unpacks a topic by position. A decoder refuses a message that does not have
the layout with :class:`CodecError`, whose text says what is wrong (the node logs it and
reports it on ``/knee/fault``).

===============================  ==================================  ==================================
topic                            encode                              decode
===============================  ==================================  ==================================
``/knee/fsm/state``              :func:`encode_fsm_state`            :func:`decode_fsm_state`
``/knee/impedance``              :func:`encode_impedance`            :func:`decode_impedance`
``/knee/impedance_command``      :func:`encode_impedance_command`    :func:`decode_impedance_command`
``/knee/impedance_bounds``       :func:`encode_bounds`               :func:`decode_bounds`
``/pice/request``                :func:`encode_request`              :func:`decode_request`
``/pice/action``                 :func:`encode_action`               :func:`decode_action`
``/pice/policy``                 :func:`encode_policy`               :func:`decode_policy`
DiagnosticArray topics           :func:`encode_status`               :func:`decode_status`
===============================  ==================================  ==================================

The DiagnosticArray topics (:data:`STATUS_TOPICS`: ``/knee/fault``, ``/diagnostics``,
``/knee/gait_event``, ``/ground_truth/gait_event``, ``/tuner/update``) carry one status per
message and share one pair. The 1 kHz ``/knee/fsm/state`` rows go out and come in through the
serialised templates of :mod:`kneesim_core.node_support` (``fsm_state_template``), whose bytes are
those of :func:`encode_fsm_state` (tested); a row read from the template is checked with
:func:`fsm_state_of_row`, the same check :func:`decode_fsm_state` makes.

No rclpy import: the message class comes from :func:`kneesim_core.contract.msg_type`.
"""

from __future__ import annotations

from array import array
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from kneesim_core import contract as c
from kneesim_core.phases import IMPEDANCE_SHAPE, IMPEDANCE_SIZE, N_PARAMS, N_PHASES, STATE_DIM

SAMPLE_WIDTH = len(c.SAMPLE_FIELDS)
FSM_STATE_WIDTH = len(c.FSM_STATE_FIELDS)
# /knee/impedance and /knee/impedance_command: the (N_PHASES, N_PARAMS) impedance, then the update index.
IMPEDANCE_WIDTH = IMPEDANCE_SIZE + 1
IMPEDANCE_INDEX = IMPEDANCE_SIZE  # where the update index sits (fuzzers draw it on its own)
BOUNDS_SHAPE = (2, N_PARAMS)  # /knee/impedance_bounds: rows low, high
STATUS_TOPICS = (c.FAULT, c.DIAGNOSTICS, c.GAIT_EVENT, c.TRUTH_EVENT, c.TUNER_UPDATE)
STATUS_LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}  # diagnostic_msgs/DiagnosticStatus levels
REQUEST_HEAD = 2 + N_PHASES * STATE_DIM  # /pice/request: update index, reset, then x per phase


class CodecError(ValueError):
    """A message that does not have its topic's layout; the text says what is wrong."""


def multiarray(dims: Sequence[tuple[str, int]], extra: int = 0, leading: int = 0) -> Any:
    """A zeroed Float64MultiArray with a row-major layout of ``dims``.

    ``leading`` elements (an index or a stamp) come before the array
    (``layout.data_offset``), ``extra`` elements after it.
    """
    message_type = c.msg_type("std_msgs/msg/Float64MultiArray")
    dimension = c.msg_type("std_msgs/msg/MultiArrayDimension")
    msg = message_type()
    stride = int(np.prod([size for _, size in dims]))
    total = stride
    for label, size in dims:
        msg.layout.dim.append(dimension(label=label, size=size, stride=stride))
        stride //= size
    msg.layout.data_offset = leading
    msg.data = array("d", [0.0] * (leading + total + extra))
    return msg


# -- /knee/fsm/state ----------------------------------------------------------------------------

class FsmState(NamedTuple):
    """One ``/knee/fsm/state`` row, the fields of :data:`kneesim_core.contract.FSM_STATE_FIELDS`.

    Attributes
    ----------
    t : float
        Sample time [s].
    knee_angle : float
        [rad].
    knee_velocity : float
        [rad/s].
    pylon_load : float
        Axial load [N].
    torque : float
        Commanded torque [Nm].
    phase : float
        Phase code as on the wire: 0 .. N_PHASES - 1, or ``SAFE_PHASE_CODE`` in safe mode.
    """

    t: float
    knee_angle: float
    knee_velocity: float
    pylon_load: float
    torque: float
    phase: float


def encode_fsm_state(state: Sequence[float]) -> Any:
    """``/knee/fsm/state``: one row of FSM_STATE_FIELDS (an :class:`FsmState` or its values)."""
    msg = multiarray((("field", FSM_STATE_WIDTH),))
    msg.data = array("d", state)
    return msg


def fsm_state_of_row(row: Sequence[float]) -> FsmState:
    """A row read from the wire as an :class:`FsmState`.

    Raises
    ------
    CodecError
        If the row does not hold one value per field, or its time is not finite.
    """
    if len(row) != FSM_STATE_WIDTH:
        raise CodecError(f"{len(row)} values")
    state = FsmState(*row)
    if not np.isfinite(state.t):
        raise CodecError(f"time {state.t}")
    return state


def decode_fsm_state(msg: Any) -> FsmState:
    """Inverse of :func:`encode_fsm_state` (see :func:`fsm_state_of_row` for what is refused)."""
    return fsm_state_of_row(tuple(msg.data))


# -- /knee/impedance, /knee/impedance_command ---------------------------------------------------

class Impedance(NamedTuple):
    """A decoded ``/knee/impedance`` or ``/knee/impedance_command``.

    Attributes
    ----------
    impedance : ndarray, shape (N_PHASES, N_PARAMS)
        K [Nm/deg], theta_e [deg], C [Nms/deg] per phase.
    index : float
        The update index (-1: the initial set on /knee/impedance). A float as on the wire:
        fsm_ic refuses a command whose index is no integer with its own reason.
    """

    impedance: np.ndarray
    index: float


def _encode_impedance(impedance: np.ndarray, index: float) -> Any:
    msg = multiarray(c.IMPEDANCE_DIMS, extra=1)
    msg.data = array("d", [*np.ravel(impedance), float(index)])
    return msg


def _impedance_of(data: np.ndarray) -> Impedance:
    return Impedance(data[:IMPEDANCE_SIZE].reshape(IMPEDANCE_SHAPE), float(data[IMPEDANCE_INDEX]))


def encode_impedance(impedance: np.ndarray, index: float) -> Any:
    """``/knee/impedance``: ``[impedance (N_PHASES x N_PARAMS), index]``, the set in force."""
    return _encode_impedance(impedance, index)


def decode_impedance(msg: Any) -> Impedance:
    """Inverse of :func:`encode_impedance`.

    Raises
    ------
    CodecError
        If the message does not hold IMPEDANCE_WIDTH finite values.
    """
    data = np.asarray(msg.data, dtype=float)
    if data.size != IMPEDANCE_WIDTH or not np.isfinite(data).all():
        raise CodecError(f"{data.size} values, {IMPEDANCE_WIDTH} finite needed")
    return _impedance_of(data)


def encode_impedance_command(impedance: np.ndarray, index: int) -> Any:
    """``/knee/impedance_command``: the layout of /knee/impedance, the index that of the update."""
    return _encode_impedance(impedance, index)


def decode_impedance_command(msg: Any) -> Impedance:
    """Inverse of :func:`encode_impedance_command`. Only the size is checked: fsm_ic refuses a
    non-finite index or impedance with a reason of its own (index, bounds, rate limit).

    Raises
    ------
    CodecError
        If the message does not hold IMPEDANCE_WIDTH values.
    """
    data = np.asarray(msg.data, dtype=float)
    if data.size != IMPEDANCE_WIDTH:
        raise CodecError(f"expected {IMPEDANCE_WIDTH} values ({N_PHASES}x{N_PARAMS} impedance + update index), "
                         f"got {data.size}")
    return _impedance_of(data)


# -- /knee/impedance_bounds ---------------------------------------------------------------------

def encode_bounds(bounds: np.ndarray) -> Any:
    """``/knee/impedance_bounds``: rows low and high, columns K, theta_e, C, shape (2, N_PARAMS)."""
    msg = multiarray(c.BOUNDS_DIMS)
    msg.data = array("d", np.ravel(bounds))
    return msg


def decode_bounds(msg: Any) -> np.ndarray:
    """Inverse of :func:`encode_bounds`: shape (2, N_PARAMS). Whether they are bounds (low <= high,
    K and C >= 0) is for ``knee_fsm_ic.impedance.ImpedanceBounds.from_array`` to say.

    Raises
    ------
    CodecError
        If the message does not hold 2 * N_PARAMS finite values.
    """
    data = np.asarray(msg.data, dtype=float)
    if data.size != 2 * N_PARAMS or not np.isfinite(data).all():
        raise CodecError(f"bounds must be {BOUNDS_SHAPE} finite values, got {data.size} values")
    return data.reshape(BOUNDS_SHAPE)


# -- /pice/request ------------------------------------------------------------------------------

class Transitions(NamedTuple):
    """The transition samples of a request, one row each: the columns of
    :data:`kneesim_core.contract.SAMPLE_FIELDS` by name.

    Attributes
    ----------
    phase : ndarray, shape (n,)
    x, x_next : ndarray, shape (n, STATE_DIM)
        Scaled state before and after.
    u : ndarray, shape (n, N_PARAMS)
        Normalised action.
    g : ndarray, shape (n,)
        Stage cost.
    """

    phase: np.ndarray
    x: np.ndarray
    u: np.ndarray
    g: np.ndarray
    x_next: np.ndarray

    @classmethod
    def from_samples(cls, samples: Sequence[tuple[int, Any]]) -> Transitions:
        """From ``(phase, sample)`` pairs, each sample with ``x``, ``u``, ``g``, ``x_next``
        (:class:`pice_tuner.samples.Sample`)."""
        return cls(np.array([float(phase) for phase, _ in samples]),
                   np.array([s.x for _, s in samples], dtype=float).reshape(-1, STATE_DIM),
                   np.array([s.u for _, s in samples], dtype=float).reshape(-1, N_PARAMS),
                   np.array([s.g for _, s in samples], dtype=float),
                   np.array([s.x_next for _, s in samples], dtype=float).reshape(-1, STATE_DIM))

    @classmethod
    def from_rows(cls, rows: np.ndarray) -> Transitions:
        ends = np.cumsum([1, STATE_DIM, N_PARAMS, 1])
        phase, x, u, g, x_next = np.split(np.asarray(rows, dtype=float).reshape(-1, SAMPLE_WIDTH), ends, axis=1)
        return cls(phase[:, 0], x, u, g[:, 0], x_next)

    def rows(self) -> np.ndarray:
        """Shape (n, len(SAMPLE_FIELDS)), the wire order."""
        return np.column_stack([self.phase, self.x, self.u, self.g, self.x_next]).reshape(-1, SAMPLE_WIDTH)


class Request(NamedTuple):
    """A decoded ``/pice/request``.

    Attributes
    ----------
    index : int
        Update index.
    reset : bool
        The update is a safety reset.
    x : ndarray, shape (N_PHASES, STATE_DIM)
        Scaled state per phase.
    samples : Transitions
        The transitions completed by this window.
    """

    index: int
    reset: bool
    x: np.ndarray
    samples: Transitions


def encode_request(index: int, reset: bool, x: np.ndarray, samples: Transitions) -> Any:
    """``/pice/request``: ``[index, reset, x (N_PHASES x STATE_DIM), samples (n x 9)]``."""
    rows = samples.rows()
    msg = multiarray(c.STATE_DIMS, leading=2, extra=rows.size)
    msg.data = array("d", [index, float(reset), *np.ravel(x), *rows.ravel()])
    return msg


def decode_request(msg: Any) -> Request:
    """Inverse of :func:`encode_request`.

    Raises
    ------
    CodecError
        If the size does not fit the layout, the head is not finite, the index is no integer
        or a sample's phase is not a phase.
    """
    data = np.asarray(msg.data, dtype=float)
    if data.size < REQUEST_HEAD or (data.size - REQUEST_HEAD) % SAMPLE_WIDTH:
        raise CodecError(f"{data.size} values")
    if not np.isfinite(data[:REQUEST_HEAD]).all():
        raise CodecError("non-finite index, reset or state")
    if data[0] != round(data[0]) or abs(data[0]) > 2**31:
        raise CodecError(f"update index {data[0]} is not an integer")
    samples = data[REQUEST_HEAD:].reshape(-1, SAMPLE_WIDTH)
    if len(samples) and not np.isin(samples[:, 0], range(N_PHASES)).all():
        raise CodecError(f"sample phase not in 0..{N_PHASES - 1}: {samples[:, 0].tolist()[:8]}")
    return Request(int(data[0]), bool(data[1]), data[2:REQUEST_HEAD].reshape(N_PHASES, STATE_DIM),
                   Transitions.from_rows(samples))


# -- /pice/action -------------------------------------------------------------------------------

def encode_action(index: int, u: np.ndarray) -> Any:
    """``/pice/action``: ``[index, u (N_PHASES x N_PARAMS)]``, u the normalised increments."""
    msg = multiarray(c.ACTION_DIMS, leading=1)
    msg.data = array("d", [float(index), *np.ravel(u)])
    return msg


def decode_action(msg: Any) -> tuple[int, np.ndarray]:
    """Inverse of :func:`encode_action`: ``(index, u)``, u of shape (N_PHASES, N_PARAMS).

    Raises
    ------
    CodecError
        If the message does not hold 1 + N_PHASES * N_PARAMS finite values, or the index
        is no integer.
    """
    data = np.asarray(msg.data, dtype=float)
    if data.size != 1 + IMPEDANCE_SIZE or not np.isfinite(data).all():
        raise CodecError(f"{data.size} values, {1 + IMPEDANCE_SIZE} finite needed")
    if data[0] != round(data[0]) or abs(data[0]) > 2**31:
        raise CodecError(f"update index {data[0]} is not an integer")
    return int(data[0]), data[1:].reshape(IMPEDANCE_SHAPE)


# -- /pice/policy -------------------------------------------------------------------------------

def encode_policy(version: int, H: np.ndarray) -> Any:
    """``/pice/policy``: ``[version, H (N_PHASES x n x n)]``, n = STATE_DIM + N_PARAMS."""
    msg = multiarray(c.POLICY_DIMS, leading=1)
    msg.data = array("d", [float(version), *np.ravel(H)])
    return msg


def decode_policy(msg: Any) -> tuple[int, np.ndarray]:
    """Inverse of :func:`encode_policy`: ``(version, H)``, H of shape (N_PHASES, n, n).

    Raises
    ------
    CodecError
        If the message does not hold 1 + N_PHASES * n * n finite values.
    """
    n = c.POLICY_DIMS[1][1]
    data = np.asarray(msg.data, dtype=float)
    if data.size != 1 + N_PHASES * n * n or not np.isfinite(data).all():
        raise CodecError(f"{data.size} values, {1 + N_PHASES * n * n} finite needed")
    return int(data[0]), data[1:].reshape(N_PHASES, n, n)


# -- DiagnosticArray topics (STATUS_TOPICS) -----------------------------------------------------

class Status(NamedTuple):
    """The one status of a DiagnosticArray message of :data:`STATUS_TOPICS`.

    Attributes
    ----------
    name, message : str
        ``NODE/kind`` (faults), ``NODE`` (/diagnostics) or the status names of the contract;
        the text.
    level : int
        0 OK, 1 WARN, 2 ERROR, 3 STALE.
    stamp_ns : int
        Header stamp [ns] (sim time).
    values : dict of str to str
        The key-values, in order.
    """

    name: str
    message: str
    level: int
    stamp_ns: int
    values: dict[str, str]


def encode_status(name: str, message: str, values: dict[str, Any], stamp: Any = None,
                  level: bytes = b"\x00") -> Any:
    """A DiagnosticArray with one status; values are written with ``str`` (floats with repr).

    ``stamp`` is a builtin_interfaces/Time (None: zero), ``level`` a DiagnosticStatus level
    (``DiagnosticStatus.OK`` ... ``STALE``, one byte).
    """
    msg = c.msg_type("diagnostic_msgs/msg/DiagnosticArray")()
    key_value = c.msg_type("diagnostic_msgs/msg/KeyValue")
    if stamp is not None:
        msg.header.stamp = stamp
    status = c.msg_type("diagnostic_msgs/msg/DiagnosticStatus")(level=level, name=name, message=message)
    status.values = [key_value(key=k, value=repr(v) if isinstance(v, float) else str(v))
                     for k, v in values.items()]
    msg.status = [status]
    return msg


def decode_status(msg: Any) -> Status:
    """Inverse of :func:`encode_status`, for a message from rclpy or from rosbags (whose level is an int).

    Raises
    ------
    CodecError
        If the message does not hold exactly one status, its level is not one of
        :data:`STATUS_LEVELS`, or a key repeats.
    """
    if len(msg.status) != 1:
        raise CodecError(f"{len(msg.status)} statuses, 1 needed")
    status = msg.status[0]
    level = status.level[0] if isinstance(status.level, bytes | bytearray) else int(status.level)
    if level not in STATUS_LEVELS:
        raise CodecError(f"level {level} not one of {sorted(STATUS_LEVELS)}")
    values = {kv.key: kv.value for kv in status.values}
    if len(values) != len(status.values):
        raise CodecError(f"repeated key in {[kv.key for kv in status.values]}")
    stamp = msg.header.stamp
    return Status(status.name, status.message, level, stamp.sec * 1_000_000_000 + stamp.nanosec, values)


# -- the pair of each topic ---------------------------------------------------------------------

# Every contract topic whose message is structured by a layout (not a standard message read
# field by field) and its encode/decode pair; the README's contract table names them.
CODECS = {
    c.FSM_STATE.name: (encode_fsm_state, decode_fsm_state),
    c.IMPEDANCE.name: (encode_impedance, decode_impedance),
    c.IMPEDANCE_COMMAND.name: (encode_impedance_command, decode_impedance_command),
    c.IMPEDANCE_BOUNDS.name: (encode_bounds, decode_bounds),
    c.PICE_REQUEST.name: (encode_request, decode_request),
    c.PICE_ACTION.name: (encode_action, decode_action),
    c.PICE_POLICY.name: (encode_policy, decode_policy),
    **{topic.name: (encode_status, decode_status) for topic in STATUS_TOPICS},
}
