"""CDR compatibility between rclpy (Fast CDR) and ``rosbags``.

Both sides speak XCDR1 little endian, but they disagree on one corner: for an *empty* sequence of an
8-byte primitive (``float64[]``, ``int64[]``, …), Fast CDR aligns the (absent) elements to 8 bytes and
rosbags does not. Such a message (e.g. ``sensor_msgs/JointState`` with empty ``effort``, an empty
``Float64MultiArray``) is what rclpy sends, a full ROS 2 install reads it, but
``typestore.deserialize_cdr`` rejects it ("CDR message size mismatch") or misreads the next field.

rclpy, in turn, reads rosbags' tighter encoding. So the recorder keeps every message's bytes as they
came off the wire, *unless* rosbags cannot read them: then it re-encodes the message with rosbags'
serializer (:func:`reencode_for_rosbags`), which both readers accept. The recorder counts these.
"""

from __future__ import annotations

import importlib
from functools import cache
from typing import Any

import numpy as np
from rclpy.serialization import deserialize_message
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from pher_msgs_py.bag.errors import UnreadableMessageError

# rosbags' Nodetype values (rosbags.interfaces.Nodetype): BASE, NAME, ARRAY, SEQUENCE
_BASE, _NAME, _ARRAY, _SEQUENCE = 1, 2, 3, 4
_NUMPY_DTYPES = {
    "bool": np.bool_,
    "byte": np.uint8,
    "char": np.uint8,
    "int8": np.int8,
    "uint8": np.uint8,
    "int16": np.int16,
    "uint16": np.uint16,
    "int32": np.int32,
    "uint32": np.uint32,
    "int64": np.int64,
    "uint64": np.uint64,
    "float32": np.float32,
    "float64": np.float64,
}


@cache
def typestore() -> Typestore:
    """The Jazzy typestore every bag of this project is written and read with."""
    return get_typestore(Stores.ROS2_JAZZY)


def import_message_class(msgtype: str) -> Any:
    """``'std_msgs/msg/String'`` → the rclpy message class; raises ``ImportError``/``ValueError`` with the name."""
    parts = msgtype.split("/")
    if len(parts) != 3 or not all(parts):
        raise ValueError(f"message type {msgtype!r} is not of the form package/msg/Name")
    package, kind, name = parts
    module = importlib.import_module(f"{package}.{kind}")
    try:
        return getattr(module, name)
    except AttributeError:
        raise ImportError(f"module {package}.{kind} has no type {name!r}") from None


def rosbags_can_read(cdr: bytes | memoryview, msgtype: str) -> bool:
    """True when ``typestore().deserialize_cdr`` accepts these bytes."""
    try:
        typestore().deserialize_cdr(bytes(cdr), msgtype)
    except Exception:  # rosbags raises assorted errors (AssertionError, struct.error, ...) on bad input
        return False
    return True


def _convert(store: Typestore, msgtype: str, message: Any) -> Any:
    """An rclpy message → the equivalent rosbags message object, field by field."""
    _, fields = store.fielddefs[msgtype]
    values = {name: _convert_field(store, desc, getattr(message, name)) for name, desc in fields}
    return store.types[msgtype](**values)


def _convert_field(store: Typestore, desc: Any, value: Any) -> Any:
    kind, detail = desc
    if kind == _BASE:
        return value
    if kind == _NAME:
        return _convert(store, detail, value)
    (element_kind, element_detail), _bound = detail
    if element_kind == _BASE and element_detail[0] in _NUMPY_DTYPES:
        if isinstance(value, bytes | bytearray):
            return np.frombuffer(bytes(value), dtype=np.uint8).copy()
        if isinstance(value, list | tuple) and value and isinstance(value[0], bytes):
            return np.array([v[0] for v in value], dtype=np.uint8)
        return np.asarray(value, dtype=_NUMPY_DTYPES[element_detail[0]])
    if element_kind == _BASE:  # string / wstring sequences
        return list(value)
    return [_convert(store, element_detail, item) for item in value]


def reencode_for_rosbags(cdr: bytes | memoryview, msgtype: str, topic: str = "?") -> bytes:
    """Deserialize with rclpy and re-serialize with rosbags; the result is readable by both."""
    try:
        message = deserialize_message(bytes(cdr), import_message_class(msgtype))
        store = typestore()
        return bytes(store.serialize_cdr(_convert(store, msgtype, message), msgtype))
    except Exception as error:
        raise UnreadableMessageError(topic, msgtype, f"{type(error).__name__}: {error}") from None


def make_rosbags_readable(cdr: bytes | memoryview, msgtype: str, topic: str = "?") -> tuple[bytes, Any, bool]:
    """``(bytes, rosbags message, reencoded)``: the wire bytes if rosbags reads them, else the re-encoding."""
    data = bytes(cdr)
    try:
        return data, typestore().deserialize_cdr(data, msgtype), False
    except Exception:  # see rosbags_can_read
        data = reencode_for_rosbags(cdr, msgtype, topic)
        return data, typestore().deserialize_cdr(data, msgtype), True
