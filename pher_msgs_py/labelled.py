"""Labelled segments on top of ``std_msgs/*MultiArray`` (this project's convention), as plain data.

A record is a flat ``data`` vector cut into named segments. For segment ``i``:

    layout.dim[i].label  = the segment's name
    layout.dim[i].size   = its length
    layout.dim[i].stride = its offset in ``data`` (the running sum of the sizes before it)
    layout.data_offset   = 0,   len(data) = Σ size

So an echoed or recorded message shows what each number is, and a reader needs no side channel. The
codec validates labels (order, missing, extra), sizes, offsets, and finiteness, raising
:class:`~pher_msgs_py.errors.ContractError` that names the segment at fault.

Integers (episode and step ids, counters) travel as float64, which is exact for every integer up to
2**53; :func:`integer_value` rejects anything that is not such an integer.

This module imports no ROS: :func:`encode` builds a :class:`LabelledArray` (the message's fields as plain
tuples and a numpy ``data`` vector), and :func:`decode` reads anything shaped like a ``*MultiArray`` (a
:class:`LabelledArray`, an rclpy message, a rosbags one). :mod:`pher_msgs_py.ros_messages` turns a
:class:`LabelledArray` into the rclpy message, field for field, so the wire bytes are those of the message.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Protocol

import numpy as np
import numpy.typing as npt

from pher_msgs_py.errors import ContractError, Violation

FloatArray = npt.NDArray[np.float64]
MAX_EXACT_INTEGER = 2**53
FLOAT64 = np.dtype(np.float64)
"""The ``data`` type of a ``Float64MultiArray``; ``float32`` is a ``Float32MultiArray``, ``uint8`` a ``UInt8MultiArray``."""


class Dimension(NamedTuple):
    """One ``std_msgs/MultiArrayDimension``: a segment's label, size and offset (``stride``) in ``data``."""

    label: str
    size: int
    stride: int


@dataclass(frozen=True)
class Layout:
    """``std_msgs/MultiArrayLayout``: the segments, in order, and ``data_offset``."""

    dim: tuple[Dimension, ...]
    data_offset: int = 0


@dataclass(frozen=True, eq=False)
class LabelledArray:
    """A ``*MultiArray`` message as plain data; ``data.dtype`` says which (see :data:`FLOAT64`)."""

    layout: Layout
    data: npt.NDArray[Any] = field(repr=False)


class DimensionLike(Protocol):
    """A ``MultiArrayDimension``: :class:`Dimension`, rclpy's or rosbags'."""

    @property
    def label(self) -> str: ...
    @property
    def size(self) -> int: ...
    @property
    def stride(self) -> int: ...


class LayoutLike(Protocol):
    @property
    def dim(self) -> Sequence[DimensionLike]: ...
    @property
    def data_offset(self) -> int: ...


class MultiArray(Protocol):
    """Anything shaped like a ``std_msgs/*MultiArray``: a :class:`LabelledArray`, an rclpy or a rosbags message."""

    @property
    def layout(self) -> LayoutLike: ...
    @property
    def data(self) -> Any: ...


def values_of(message: MultiArray) -> npt.NDArray[Any]:
    """``message.data`` as a numpy array of its own type (no copy for numpy data or an rclpy ``array.array``)."""
    data = message.data
    return data if isinstance(data, np.ndarray) else np.asarray(data)


def layout_of(sizes: Sequence[tuple[str, int]]) -> Layout:
    """The layout of non-empty segments ``(label, size)`` laid end to end, in order."""
    dims = []
    offset = 0
    for label, size in sizes:
        dims.append(Dimension(label, size, offset))
        offset += size
    return Layout(tuple(dims))


def encode(segments: Sequence[tuple[str, npt.ArrayLike]], dtype: npt.DTypeLike = FLOAT64) -> LabelledArray:
    """Build a labelled array from ``(label, values)`` pairs, in order; every segment must be non-empty."""
    dtype = np.dtype(dtype)
    dims = []
    parts = []
    offset = 0
    for label, values in segments:
        flat = np.asarray(values, dtype=dtype).reshape(-1)
        if flat.size == 0:
            # An empty float sequence is also what rosbags cannot read back from rclpy's CDR (docs/topics.md).
            record = "Float32MultiArray" if dtype == np.float32 else "Float64MultiArray"
            raise ContractError(record, label, Violation.WRONG_SIZE, "segments must not be empty")
        dims.append(Dimension(label, int(flat.size), offset))
        parts.append(flat)
        offset += int(flat.size)
    data = np.concatenate(parts) if parts else np.empty(0, dtype=dtype)
    return LabelledArray(Layout(tuple(dims)), data)


def decode(
    message: MultiArray,
    record: str,
    expected: Sequence[tuple[str, int | None]],
) -> dict[str, FloatArray]:
    """Split a labelled message into float64 segments, checking it against ``expected``.

    ``expected`` lists ``(label, size)`` in order; a size of ``None`` accepts any length >= 1. Values are
    returned as float64 copies; NaN and inf are *not* checked here (see :func:`require_finite`).
    """
    dims = list(message.layout.dim)
    if message.layout.data_offset != 0:
        raise ContractError(
            record, "layout.data_offset", Violation.BAD_LAYOUT, f"must be 0, got {message.layout.data_offset}"
        )
    labels = [d.label for d in dims]
    expected_labels = [label for label, _ in expected]
    if labels != expected_labels:
        for label in expected_labels:
            if label not in labels:
                raise ContractError(
                    record, label, Violation.MISSING_LABEL, f"labels are {labels}, expected {expected_labels}"
                )
        for label in labels:
            if label not in expected_labels:
                raise ContractError(
                    record, label, Violation.EXTRA_LABEL, f"labels are {labels}, expected {expected_labels}"
                )
        raise ContractError(
            record, "layout.dim", Violation.BAD_LAYOUT, f"labels {labels} are out of order, expected {expected_labels}"
        )
    data = values_of(message)
    offset = 0
    out: dict[str, FloatArray] = {}
    for dim, (label, size) in zip(dims, expected, strict=True):
        if size is not None and dim.size != size:
            raise ContractError(record, label, Violation.WRONG_SIZE, f"has size {dim.size}, expected {size}")
        if dim.size < 1:
            raise ContractError(record, label, Violation.WRONG_SIZE, "is empty")
        if dim.stride != offset:
            raise ContractError(
                record, label, Violation.BAD_LAYOUT, f"stride (offset) is {dim.stride}, expected {offset}"
            )
        out[label] = data[offset : offset + dim.size].astype(np.float64)
        offset += dim.size
    if data.size != offset:
        raise ContractError(
            record, "data", Violation.WRONG_SIZE, f"has {data.size} values, the layout describes {offset}"
        )
    return out


def require_finite(record: str, label: str, values: FloatArray) -> None:
    if not np.isfinite(values).all():  # the method, not np.all: a per-step path (~2 µs less per call)
        raise ContractError(record, label, Violation.NON_FINITE, f"contains NaN or inf: {values.tolist()}")


def scalar(record: str, label: str, values: FloatArray) -> float:
    if values.size != 1:
        raise ContractError(record, label, Violation.WRONG_SIZE, f"has size {values.size}, expected 1")
    return float(values[0])


def integer_value(record: str, label: str, value: float, minimum: int = 0) -> int:
    """A float64 that must hold an exact integer in [minimum, 2**53]."""
    if not np.isfinite(value) or value != np.floor(value):
        raise ContractError(record, label, Violation.NON_INTEGER, f"must be an integer, got {value!r}")
    if not minimum <= value <= MAX_EXACT_INTEGER:
        raise ContractError(record, label, Violation.OUT_OF_RANGE, f"must be in [{minimum}, 2**53], got {value!r}")
    return int(value)


def flag_value(record: str, label: str, value: float) -> bool:
    """A float64 that must be exactly 0.0 or 1.0."""
    if value not in (0.0, 1.0):
        raise ContractError(record, label, Violation.BAD_FLAG, f"must be 0 or 1, got {value!r}")
    return value == 1.0


def check_integer_field(record: str, label: str, value: int, minimum: int = 0) -> None:
    """Validate an integer on the way out (so that no encoder writes what from_msg would reject)."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ContractError(record, label, Violation.NON_INTEGER, f"must be an int, got {type(value).__name__}")
    if not minimum <= int(value) <= MAX_EXACT_INTEGER:
        raise ContractError(record, label, Violation.OUT_OF_RANGE, f"must be in [{minimum}, 2**53], got {value}")


def as_vector(record: str, label: str, values: npt.ArrayLike) -> FloatArray:
    array_ = np.asarray(values, dtype=np.float64)
    if array_.ndim != 1 or array_.size < 1:
        raise ContractError(
            record, label, Violation.WRONG_SIZE, f"must be a non-empty vector, got shape {array_.shape}"
        )
    return array_
