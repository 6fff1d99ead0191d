"""Encode/decode pairs of the tuner's Float64MultiArray topics, beside their contract entries.

The layouts are those of :mod:`kneesim_core.contract` (``STATE_DIMS``, ``SAMPLE_FIELDS``,
``ACTION_DIMS``, ``POLICY_DIMS``); the publisher encodes and the subscriber decodes with the pair
of the topic, so no node packs or unpacks a topic by position. A decoder refuses a message that
does not have the layout with :class:`CodecError`, whose text says what is wrong (the node logs
it and reports it on ``/knee/fault``).

=====================  ============================================  ==========================
topic                  encode                                        decode
=====================  ============================================  ==========================
``/pice/request``      :func:`encode_request`                        :func:`decode_request`
``/pice/action``       :func:`encode_action`                         :func:`decode_action`
``/pice/policy``       :func:`encode_policy`                         :func:`decode_policy`
=====================  ============================================  ==========================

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
