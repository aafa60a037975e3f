"""ROS parameter helpers every node of the stack shares (the sim, policy and learner nodes)."""

from __future__ import annotations

import math

from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter

from pher_msgs_py.topics import check_sim_id


class NodeParameterError(ValueError):
    """A node's own parameter (not a LearnerConfig field) is out of range; the message names it."""


def string_list(node: Node, name: str) -> list[str]:
    """Declare a string-array parameter and read it: ``-p name:="[a, b]"`` or ``-p name:=a,b``; not given: ``[]``."""
    node.declare_parameter(name, Parameter.Type.STRING_ARRAY)
    try:
        value = node.get_parameter(name).value
    except ParameterUninitializedException:  # not given at all: empty (e.g. sim_ids → discover)
        return []
    if value is None:
        return []
    if isinstance(value, str):  # -p name:=a,b
        return [v.strip() for v in value.split(",") if v.strip()]
    return [str(v) for v in value]


def sim_id_list(node: Node, name: str) -> list[str]:
    """:func:`string_list` of sim ids, each checked (:func:`pher_msgs_py.topics.check_sim_id`)."""
    values = string_list(node, name)
    for value in values:
        try:
            check_sim_id(value)
        except ValueError as error:
            raise NodeParameterError(f"parameter {name}: {error}") from None
    return values


def int_parameter(node: Node, name: str, default: int, minimum: int) -> int:
    """Declare and read an integer parameter; NodeParameterError below ``minimum``."""
    value = int(node.declare_parameter(name, default).value)
    if value < minimum:
        raise NodeParameterError(f"parameter {name} must be >= {minimum}, got {value}")
    return value


def positive_float_parameter(node: Node, name: str, default: float) -> float:
    """Declare and read a float parameter that must be finite and > 0 (a period, say)."""
    value = float(node.declare_parameter(name, default).value)
    if not (math.isfinite(value) and value > 0):
        raise NodeParameterError(f"parameter {name} must be a finite number > 0, got {value}")
    return value
