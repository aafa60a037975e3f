"""The stack's message contract in pure Python: records, codecs, topics and QoS.

Every record maps onto a common_interfaces type (see docs/topics.md):

- :class:`StepRecord` ↔ ``std_msgs/Float64MultiArray`` (labelled segments)
- :class:`JointCommand` ↔ ``std_msgs/Float64MultiArray`` (labelled segments)
- :class:`EnvSpec` ↔ ``std_msgs/String`` (JSON)
- :class:`WeightsPayload` ↔ ``std_msgs/UInt8MultiArray`` (JSON manifest + raw little-endian tensors)
- :class:`LearnerStats`, :class:`PolicyStats` ↔ ``std_msgs/Float64MultiArray`` (labelled scalars)

A malformed message raises :class:`ContractError`. The records and codecs import no ROS: they encode to plain
data (:class:`~pher_msgs_py.labelled.LabelledArray`, JSON) and decode anything shaped like the message;
:func:`pher_msgs_py.ros_messages.to_msg` builds the rclpy message for the node shells and tools.
"""

from pher_msgs_py.command import JointCommand
from pher_msgs_py.errors import ContractError, Violation
from pher_msgs_py.spec import EnvSpec
from pher_msgs_py.stats import LearnerStats, PolicyStats
from pher_msgs_py.step import SegmentSizes, StepRecord
from pher_msgs_py.topics import CONTRACT_VERSION
from pher_msgs_py.weights import WeightsManifest, WeightsPayload

__all__ = [
    "CONTRACT_VERSION",
    "ContractError",
    "EnvSpec",
    "JointCommand",
    "LearnerStats",
    "PolicyStats",
    "SegmentSizes",
    "StepRecord",
    "Violation",
    "WeightsManifest",
    "WeightsPayload",
]
