"""Generic message introspection for echo: any rclpy message → plain YAML-able data, field paths, CSV,
and the decoded view (``--decode``) of this project's records.

Works from ``get_fields_and_field_types()`` alone (the ROS 2 wheels this stack installs have no rosidl_runtime_py).
"""

from __future__ import annotations

import array
import json
from collections.abc import Sequence
from typing import Any

import numpy as np
import yaml

from pher_msgs_py import batch
from pher_msgs_py.stats import LearnerStats, PolicyStats

INTEGER_LABELS = frozenset(
    {
        "episode",
        "step",
        "terminated",
        "truncated",
        "is_success",
        *LearnerStats.INTEGER_FIELDS,
        *PolicyStats.INTEGER_FIELDS,
    }
)
"""Labelled segments whose float64 value is an exact integer id, counter or flag (printed as int)."""


class FlowList(list[Any]):
    """A list that YAML prints inline (``[1.0, 2.0]``), used for decoded vectors."""


class _Dumper(yaml.SafeDumper):
    pass


_Dumper.add_representer(
    FlowList, lambda dumper, data: dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=True)
)


def is_message(value: object) -> bool:
    return hasattr(type(value), "get_fields_and_field_types")


def to_plain(message: Any, no_arr: bool = False) -> Any:
    """Message → nested dicts/lists/scalars in field order; ``no_arr`` summarizes sequences like ros2."""
    if not is_message(message):
        return _plain_value(message, None, no_arr)
    out: dict[str, Any] = {}
    for name, type_name in message.get_fields_and_field_types().items():
        out[name] = _plain_value(getattr(message, name), type_name, no_arr)
    return out


def _plain_value(value: Any, type_name: str | None, no_arr: bool) -> Any:
    if is_message(value):
        return to_plain(value, no_arr)
    if isinstance(value, array.array | np.ndarray | list | tuple | bytes | bytearray):
        if no_arr:
            element = type_name or "unknown"
            if element.startswith("sequence<"):
                element = element.removeprefix("sequence<").removesuffix(">").split(",")[0]
            element = element.split("[")[0]
            return f"<sequence type: {element}, length: {len(value)}>"
        if isinstance(value, bytes | bytearray):
            return list(value)
        return [
            _plain_value(item, None, no_arr)
            for item in (value.tolist() if isinstance(value, np.ndarray | array.array) else value)
        ]
    if isinstance(value, bytes):
        return value[0] if len(value) == 1 else list(value)
    if isinstance(value, np.generic):
        return value.item()
    return value


def select_field(plain: Any, path: str, msgtype: str) -> Any:
    """``a.b.0`` → ``plain['a']['b'][0]``; ``KeyError`` with the available names if a part is missing."""
    current = plain
    walked: list[str] = []
    for part in path.split("."):
        if isinstance(current, dict) and part in current:
            current = current[part]
        elif isinstance(current, list) and part.lstrip("-").isdigit() and -len(current) <= int(part) < len(current):
            current = current[int(part)]
        else:
            where = ".".join(walked) or msgtype
            options = (
                list(current)
                if isinstance(current, dict)
                else f"indices 0..{len(current) - 1}"
                if isinstance(current, list)
                else "none (a scalar)"
            )
            raise KeyError(f"field {path!r}: {where} has no {part!r} (available: {options})")
        walked.append(part)
    return current


def flatten(plain: Any) -> list[str]:
    """Values in field order, for ``--csv``."""
    if isinstance(plain, dict):
        return [v for item in plain.values() for v in flatten(item)]
    if isinstance(plain, list):
        return [v for item in plain for v in flatten(item)]
    if isinstance(plain, float):
        return [repr(plain)]
    return [str(plain)]


def dump_yaml(plain: Any) -> str:
    """YAML as ``ros2 topic echo`` prints it (block style; floats at full precision)."""
    if not isinstance(plain, dict | list):
        return yaml.dump(plain, Dumper=_Dumper, explicit_end=False).removesuffix("...\n")
    return yaml.dump(plain, Dumper=_Dumper, sort_keys=False, default_flow_style=False, allow_unicode=True, width=10**9)


def _decode_labelled(message: Any, segments: Sequence[Any], data: Sequence[Any]) -> dict[str, Any] | None:
    labels = [d.label for d in segments]
    if not labels or not all(labels) or len(set(labels)) != len(labels) or message.layout.data_offset != 0:
        return None
    offset = 0
    out: dict[str, Any] = {}
    for dim in segments:
        if dim.stride != offset or dim.size < 1:
            return None
        out[dim.label] = _value(dim.label, [float(v) for v in data[offset : offset + dim.size]])
        offset += dim.size
    return out if offset == len(data) else None


def _value(label: str, values: list[float]) -> Any:
    if len(values) == 1:
        return int(values[0]) if label in INTEGER_LABELS and values[0].is_integer() else values[0]
    return FlowList(values)


def _decode_batch(message: Any, segments: Sequence[Any], data: Sequence[Any]) -> list[dict[str, Any]] | None:
    """A step or command batch (labels ``<sim>/<segment>``, pher_msgs_py.batch) → one named record per entry,
    ``sim`` first; a new record starts where the sim changes or a segment name repeats."""
    if message.layout.data_offset != 0:
        return None
    records: list[dict[str, Any]] = []
    offset = 0
    for dim in segments:
        sim_id, separator, name = dim.label.rpartition(batch.SEPARATOR)
        if not (separator and sim_id and name) or dim.stride != offset or dim.size < 1:
            return None
        if not records or records[-1]["sim"] != sim_id or name in records[-1]:
            records.append({"sim": sim_id})
        records[-1][name] = _value(name, [float(v) for v in data[offset : offset + dim.size]])
        offset += dim.size
    return records if offset == len(data) else None


def decode_record(message: Any, msgtype: str) -> Any | None:
    """The named view of a labelled MultiArray (a list of records for a step or command batch), a JSON String
    (spec) or a weights message; None if not one."""
    if msgtype in ("std_msgs/msg/Float64MultiArray", "std_msgs/msg/Float32MultiArray"):
        dims = list(message.layout.dim)
        if batch.is_batch(message):
            return _decode_batch(message, dims, message.data)
        return _decode_labelled(message, dims, message.data)
    if msgtype == "std_msgs/msg/String":
        try:
            parsed = json.loads(message.data)
        except json.JSONDecodeError:
            return None
        return parsed if isinstance(parsed, dict) else None
    if msgtype == "std_msgs/msg/UInt8MultiArray":
        dims = list(message.layout.dim)
        if [d.label for d in dims] != ["manifest", "payload"]:
            return None
        data = bytes(message.data)
        try:
            manifest = json.loads(data[: dims[0].size].decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError):
            return None
        return {"manifest": manifest, "payload": f"<{dims[1].size} bytes>"}
    return None
