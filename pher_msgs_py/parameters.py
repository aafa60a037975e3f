"""ROS parameter helpers every node of the stack shares (the sim, policy and learner nodes)."""

from __future__ import annotations

from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter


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
