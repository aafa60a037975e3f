"""The contract's records as rclpy messages: the one place that builds ``std_msgs`` messages from them.

The records and codecs of :mod:`pher_msgs_py` import no ROS: they encode to a
:class:`~pher_msgs_py.labelled.LabelledArray` (a ``*MultiArray`` as plain data) or JSON, and decode anything
shaped like the message (rclpy's, rosbags', or a :class:`~pher_msgs_py.labelled.LabelledArray`). The node shells,
tools and scripts publish with :func:`to_msg`, which copies those fields into the rclpy message one for one:

- :class:`~pher_msgs_py.StepRecord`, :class:`~pher_msgs_py.JointCommand`, the stats records, step and command
  batches (:mod:`pher_msgs_py.batch`) and any float64 :class:`LabelledArray` → ``std_msgs/Float64MultiArray``;
- a float32 :class:`LabelledArray` → ``std_msgs/Float32MultiArray``;
- :class:`~pher_msgs_py.WeightsPayload` (signed with ``key`` for ``run_id`` when given) and any uint8
  :class:`LabelledArray` → ``std_msgs/UInt8MultiArray``;
- :class:`~pher_msgs_py.EnvSpec` → ``std_msgs/String`` (its JSON).

So the bytes on the wire are those the records always had (docs/topics.md).
"""

from __future__ import annotations

import array
from collections.abc import Mapping, Sequence
from typing import TypeAlias, overload

import numpy as np
import numpy.typing as npt
from std_msgs.msg import (
    Float32MultiArray,
    Float64MultiArray,
    MultiArrayDimension,
    MultiArrayLayout,
    String,
    UInt8MultiArray,
)

from pher_msgs_py import labelled
from pher_msgs_py.command import JointCommand
from pher_msgs_py.labelled import LabelledArray
from pher_msgs_py.spec import EnvSpec
from pher_msgs_py.stats import LearnerStats, PolicyStats, host_counts_to_labelled
from pher_msgs_py.step import StepRecord
from pher_msgs_py.weights import WeightsPayload

MultiArrayMessage: TypeAlias = Float64MultiArray | Float32MultiArray | UInt8MultiArray
_TYPES: dict[str, tuple[type[MultiArrayMessage], str]] = {
    "float64": (Float64MultiArray, "d"),
    "float32": (Float32MultiArray, "f"),
    "uint8": (UInt8MultiArray, "B"),
}
"""``data`` dtype → (message class, ``array.array`` type code of its ``data`` field)."""


def ros_array(plain: LabelledArray) -> MultiArrayMessage:
    """The rclpy ``*MultiArray`` with ``plain``'s layout and data (the type from ``plain.data.dtype``)."""
    kind = _TYPES.get(plain.data.dtype.name)
    if kind is None:
        raise ValueError(f"no std_msgs MultiArray carries {plain.data.dtype} data")
    message_type, typecode = kind
    message = message_type()
    message.layout = MultiArrayLayout(
        dim=[MultiArrayDimension(label=d.label, size=d.size, stride=d.stride) for d in plain.layout.dim],
        data_offset=plain.layout.data_offset,
    )
    data = array.array(typecode)
    data.frombytes(np.ascontiguousarray(plain.data).tobytes())
    message.data = data
    return message


@overload
def to_msg(value: WeightsPayload, key: bytes | None = None, run_id: str = "") -> UInt8MultiArray: ...
@overload
def to_msg(value: EnvSpec) -> String: ...
@overload
def to_msg(value: StepRecord | JointCommand | LearnerStats | PolicyStats) -> Float64MultiArray: ...
@overload
def to_msg(value: LabelledArray) -> MultiArrayMessage: ...
def to_msg(
    value: StepRecord | JointCommand | LearnerStats | PolicyStats | WeightsPayload | EnvSpec | LabelledArray,
    key: bytes | None = None,
    run_id: str = "",
) -> MultiArrayMessage | String:
    """The rclpy message of a record (see the module docstring); ``key``/``run_id`` sign weights only."""
    if isinstance(value, WeightsPayload):
        return ros_array(value.to_labelled(key, run_id))
    if key is not None or run_id:
        raise TypeError(f"only weights are signed, not {type(value).__name__}")
    if isinstance(value, EnvSpec):
        return String(data=value.to_json())
    if isinstance(value, LabelledArray):
        return ros_array(value)
    return ros_array(value.to_labelled())


def encode(
    message_type: type[Float64MultiArray] | type[Float32MultiArray], segments: Sequence[tuple[str, npt.ArrayLike]]
) -> MultiArrayMessage:
    """:func:`pher_msgs_py.labelled.encode` as the rclpy message of ``message_type``."""
    dtype = np.float64 if message_type is Float64MultiArray else np.float32
    return ros_array(labelled.encode(segments, dtype))


def host_counts_to_msg(counts: Mapping[str, int]) -> Float64MultiArray:
    """``{host: episodes}`` as the message :func:`pher_msgs_py.stats.host_counts_from_msg` reads."""
    message = ros_array(host_counts_to_labelled(counts))
    assert isinstance(message, Float64MultiArray)
    return message
