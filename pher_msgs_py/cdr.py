"""Serialized ``std_msgs/Float64MultiArray`` bytes → :class:`~pher_msgs_py.labelled.LabelledArray`, without ROS.

The fast codecs (:mod:`pher_msgs_py.fast_codec`, :mod:`pher_msgs_py.batch_codec`) read bytes of the canonical
layout directly; any other bytes come here and are read field by field, so the reference decoders can say
what is wrong with them. The format is CDR (XCDR1), as rclpy and rosbags write it:

    4-byte encapsulation header: 00 00 (big endian) or 00 01 (little endian), then 2 option bytes;
    then, with every primitive aligned to its size counted from the byte after the header,
    uint32 n, n × (uint32 label length incl. NUL, the label bytes, NUL; uint32 size; uint32 stride),
    uint32 data_offset, uint32 m, m × float64.

Bytes after the doubles are ignored, as rclpy's deserializer ignores them. Anything that does not parse
(too short, an unknown header, a label without its NUL or not UTF-8) is a :class:`ValueError` naming the
field;
:func:`record_array` re-raises it as the record's :class:`~pher_msgs_py.errors.ContractError`.
"""

from __future__ import annotations

import struct
from typing import Literal

import numpy as np

from pher_msgs_py.errors import ContractError, Violation
from pher_msgs_py.labelled import Dimension, LabelledArray, Layout

HEADER_BYTES = 4
ENDIANNESS: dict[bytes, Literal[">", "<"]] = {b"\x00\x00": ">", b"\x00\x01": "<"}
"""Encapsulation kind → struct byte order (plain CDR, big and little endian)."""


class _Reader:
    """Aligned reads from the body of a CDR message (offsets count from after the 4-byte header)."""

    def __init__(self, raw: bytes, order: Literal[">", "<"]) -> None:
        self.raw = raw
        self.order = order
        self.offset = HEADER_BYTES

    def align(self, size: int) -> None:
        self.offset += -(self.offset - HEADER_BYTES) % size

    def take(self, count: int, what: str) -> bytes:
        end = self.offset + count
        if count < 0 or end > len(self.raw):
            raise ValueError(f"{what}: needs {count} bytes at offset {self.offset}, the message has {len(self.raw)}")
        chunk = self.raw[self.offset : end]
        self.offset = end
        return chunk

    def uint32(self, what: str) -> int:
        self.align(4)
        value: int = struct.unpack(self.order + "I", self.take(4, what))[0]
        return value

    def string(self, what: str) -> str:
        length = self.uint32(what)
        if length < 1:
            raise ValueError(f"{what}: a string's length counts its NUL, got 0")
        chunk = self.take(length, what)
        if chunk[-1:] != b"\0":
            raise ValueError(f"{what}: the string does not end with NUL")
        try:
            return chunk[:-1].decode("utf-8")
        except UnicodeDecodeError as error:
            raise ValueError(f"{what}: not UTF-8 ({error})") from None


def float64_multi_array(raw: bytes) -> LabelledArray:
    """The fields of the serialized ``Float64MultiArray`` ``raw``; ValueError if it is not one (module docstring)."""
    order = ENDIANNESS.get(bytes(raw[:2]))
    if order is None or len(raw) < HEADER_BYTES:
        raise ValueError(f"encapsulation header {bytes(raw[:HEADER_BYTES]).hex()!r} is not plain CDR")
    reader = _Reader(bytes(raw), order)
    count = reader.uint32("layout.dim length")
    dims = []
    for index in range(count):
        label = reader.string(f"layout.dim[{index}].label")
        size = reader.uint32(f"layout.dim[{index}].size")
        stride = reader.uint32(f"layout.dim[{index}].stride")
        dims.append(Dimension(label, size, stride))
    data_offset = reader.uint32("layout.data_offset")
    length = reader.uint32("data length")
    reader.align(8)
    data = np.frombuffer(reader.take(8 * length, "data"), dtype=np.dtype(np.float64).newbyteorder(order))
    return LabelledArray(Layout(tuple(dims), data_offset), data.astype(np.float64))


def record_array(raw: bytes, record: str) -> LabelledArray:
    """:func:`float64_multi_array`, its ValueError re-raised as the :class:`ContractError` of ``record``."""
    try:
        return float64_multi_array(raw)
    except ValueError as error:  # not a Float64MultiArray at all
        raise ContractError(record, "data", Violation.BAD_LAYOUT, f"undecodable bytes: {error}") from None
