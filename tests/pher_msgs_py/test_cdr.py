"""The ROS-free reader of serialized ``Float64MultiArray`` bytes reads what rclpy and rosbags write.

It is the fallback of the fast codecs for bytes not in a sim's canonical layout, so it must read every
layout rclpy serializes (any labels, sizes, strides, ``data_offset``) to the same fields rclpy's own
deserializer gives, big-endian CDR as well, and reject bytes that are not such a message with a
ValueError (a ContractError of the record from :func:`record_array`).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from pher_msgs_py import ContractError, StepRecord, Violation
from pher_msgs_py.cdr import float64_multi_array, record_array
from pher_msgs_py.ros_messages import to_msg
from tests.pher_msgs_py.bag.messages import step_record

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)

dimensions = st.lists(st.tuples(st.text(max_size=12), st.integers(0, 2**32 - 1), st.integers(0, 2**32 - 1)), max_size=5)
values = st.lists(st.floats(allow_nan=False, width=64), max_size=9)


def rclpy_message(dims: list[tuple[str, int, int]], data: list[float], data_offset: int) -> Float64MultiArray:
    message = Float64MultiArray()
    message.layout.dim = [MultiArrayDimension(label=label, size=size, stride=stride) for label, size, stride in dims]
    message.layout.data_offset = data_offset
    message.data = data
    return message


def fields(message: object) -> tuple[list[tuple[str, int, int]], int, bytes]:
    layout = message.layout  # type: ignore[attr-defined]
    data = np.asarray(message.data, dtype=np.float64)  # type: ignore[attr-defined]
    return [(d.label, d.size, d.stride) for d in layout.dim], layout.data_offset, data.tobytes()


@settings(max_examples=60, deadline=None)
@given(dims=dimensions, data=values, data_offset=st.integers(0, 2**32 - 1))
def test_any_layout_reads_as_rclpy_deserializes_it(
    dims: list[tuple[str, int, int]], data: list[float], data_offset: int
) -> None:
    raw = serialize_message(rclpy_message(dims, data, data_offset))
    assert fields(float64_multi_array(raw)) == fields(deserialize_message(raw, Float64MultiArray))


def test_big_endian_bytes_read_as_their_little_endian_twin() -> None:
    rosbags_type = TYPESTORE.types["std_msgs/msg/Float64MultiArray"]
    little = serialize_message(to_msg(step_record(3, 7, False)))
    message = TYPESTORE.deserialize_cdr(little, "std_msgs/msg/Float64MultiArray")
    assert isinstance(message, rosbags_type)
    big = TYPESTORE.serialize_cdr(message, "std_msgs/msg/Float64MultiArray", little_endian=False)
    assert big[:2] == b"\x00\x00" and bytes(big) != bytes(little)
    assert fields(float64_multi_array(bytes(big))) == fields(float64_multi_array(little))
    assert StepRecord.from_msg(float64_multi_array(bytes(big))).equals(step_record(3, 7, False))


@pytest.mark.parametrize("cut", [0, 3, 4, 9, 30, -1])
def test_cut_bytes_are_a_value_error(cut: int) -> None:
    raw = serialize_message(to_msg(step_record(0, 1, False)))
    with pytest.raises(ValueError, match=r"needs|header"):
        float64_multi_array(raw[:cut])


def test_an_unknown_header_and_a_label_without_nul_are_value_errors() -> None:
    raw = bytearray(serialize_message(to_msg(step_record(0, 1, False))))
    with pytest.raises(ValueError, match="not plain CDR"):
        float64_multi_array(b"\x00\x07" + bytes(raw[2:]))
    label_end = 4 + 4 + 4 + len("episode")  # header, dim count, label length, label bytes: the NUL
    raw[label_end] = ord("x")
    with pytest.raises(ValueError, match="NUL"):
        float64_multi_array(bytes(raw))


def test_record_array_names_the_record() -> None:
    with pytest.raises(ContractError) as caught:
        record_array(b"\x00\x01\x00\x00\x05", "StepRecord")
    assert (caught.value.record, caught.value.field, caught.value.violation) == (
        "StepRecord",
        "data",
        Violation.BAD_LAYOUT,
    )
