"""Labelled segments on top of ``std_msgs/*MultiArray`` (this project's convention).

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
"""

from __future__ import annotations

import array
from collections.abc import Sequence
from typing import Protocol, TypeVar

import numpy as np
import numpy.typing as npt
from std_msgs.msg import Float32MultiArray, Float64MultiArray, MultiArrayDimension

from pher_msgs_py.errors import ContractError, Violation

FloatArray = npt.NDArray[np.float64]
MAX_EXACT_INTEGER = 2**53


class _MultiArray(Protocol):
    layout: object
    data: object


MultiArrayT = TypeVar("MultiArrayT", Float64MultiArray, Float32MultiArray)


def encode(message_type: type[MultiArrayT], segments: Sequence[tuple[str, npt.ArrayLike]]) -> MultiArrayT:
    """Build a labelled message from ``(label, values)`` pairs, in order; every segment must be non-empty."""
    typecode, dtype = ("d", np.float64) if message_type is Float64MultiArray else ("f", np.float32)
    message = message_type()
    dims = []
    parts = []
    offset = 0
    for label, values in segments:
        flat = np.ascontiguousarray(np.asarray(values, dtype=dtype).reshape(-1))
        if flat.size == 0:
            # An empty float sequence is also what rosbags cannot read back from rclpy's CDR (docs/topics.md).
            raise ContractError(message_type.__name__, label, Violation.WRONG_SIZE, "segments must not be empty")
        dims.append(MultiArrayDimension(label=label, size=int(flat.size), stride=offset))
        parts.append(flat)
        offset += int(flat.size)
    message.layout.dim = dims
    message.layout.data_offset = 0
    data = array.array(typecode)
    data.frombytes(np.concatenate(parts).tobytes() if parts else b"")
    message.data = data
    return message


def decode(
    message: Float64MultiArray | Float32MultiArray,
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
    data = np.frombuffer(message.data, dtype=np.float64 if isinstance(message, Float64MultiArray) else np.float32)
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
    """Validate an integer on the way out (so that to_msg never writes what from_msg would reject)."""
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
