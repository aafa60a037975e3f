"""rclpy's ``serialize_message`` bytes of every record type must deserialize with rosbags' Jazzy typestore.

Known break (rosbags 0.11.9, checked below): rclpy/Fast CDR pads an *empty* float64 sequence to 8-byte
alignment where rosbags does not, so rosbags rejects e.g. a JointState with empty ``velocity``/``effort``
or a Float64MultiArray with empty ``data``. The contract avoids the shape: labelled segments are never
empty (the encoder refuses), and the sim fills JointState position, velocity and effort alike.
"""

from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from hypothesis import given, settings
from rclpy.serialization import serialize_message
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from pher_msgs_py import ContractError, EnvSpec, JointCommand, LearnerStats, PolicyStats, StepRecord, WeightsPayload
from pher_msgs_py.ros_messages import encode, to_msg
from tests.pher_msgs_py import strategies

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
settings.register_profile("rosbags", max_examples=60, deadline=None)


def rosbags_read(message: object, type_name: str) -> object:
    return TYPESTORE.deserialize_cdr(serialize_message(message), type_name)


@settings(settings.get_profile("rosbags"))
@given(strategies.step_records())
def test_step_record_bytes_read_by_rosbags(record: StepRecord) -> None:
    decoded = rosbags_read(to_msg(record), "std_msgs/msg/Float64MultiArray")
    assert [d.label for d in decoded.layout.dim] == [d.label for d in to_msg(record).layout.dim]  # type: ignore[attr-defined]
    assert decoded.data.tobytes() == np.frombuffer(to_msg(record).data, np.float64).tobytes()  # type: ignore[attr-defined]


@settings(settings.get_profile("rosbags"))
@given(strategies.joint_commands)
def test_command_bytes_read_by_rosbags(command: JointCommand) -> None:
    decoded = rosbags_read(to_msg(command), "std_msgs/msg/Float64MultiArray")
    assert decoded.data[2:].tobytes() == command.action.tobytes()  # type: ignore[attr-defined]


@settings(settings.get_profile("rosbags"))
@given(strategies.env_specs())
def test_spec_bytes_read_by_rosbags(spec: EnvSpec) -> None:
    assert EnvSpec.from_json(rosbags_read(to_msg(spec), "std_msgs/msg/String").data) == spec  # type: ignore[attr-defined]


@settings(settings.get_profile("rosbags"))
@given(strategies.weights_payloads())
def test_weights_bytes_read_by_rosbags(payload: WeightsPayload) -> None:
    decoded = rosbags_read(to_msg(payload), "std_msgs/msg/UInt8MultiArray")
    assert decoded.data.tobytes() == bytes(to_msg(payload).data)  # type: ignore[attr-defined]


@pytest.mark.parametrize("stats", [LearnerStats(updates=3, test_success=0.5), PolicyStats(commands_sent=9)])
def test_stats_bytes_read_by_rosbags(stats: LearnerStats | PolicyStats) -> None:
    decoded = rosbags_read(to_msg(stats), "std_msgs/msg/Float64MultiArray")
    assert decoded.data.tobytes() == np.frombuffer(to_msg(stats).data, np.float64).tobytes()  # type: ignore[attr-defined]


@pytest.mark.parametrize("joints", [1, 2, 3, 15, 24])
def test_full_joint_state_read_by_rosbags(joints: int) -> None:
    message = JointState(name=[f"j{i}" for i in range(joints)])
    message.position = [0.5] * joints
    message.velocity = [0.25] * joints
    message.effort = [0.0] * joints
    assert list(rosbags_read(message, "sensor_msgs/msg/JointState").velocity) == [0.25] * joints  # type: ignore[attr-defined]


def test_goal_and_clock_read_by_rosbags() -> None:
    pose = PoseStamped()
    pose.header.frame_id = "world"
    pose.pose.position.x = 1.25
    assert rosbags_read(pose, "geometry_msgs/msg/PoseStamped").pose.position.x == 1.25  # type: ignore[attr-defined]
    clock = Clock()
    clock.clock.sec = 7
    assert rosbags_read(clock, "rosgraph_msgs/msg/Clock").clock.sec == 7  # type: ignore[attr-defined]


@pytest.mark.parametrize(("velocity", "effort"), [(0, 0), (3, 0), (0, 3)])
def test_known_break_empty_float_sequence_in_joint_state(velocity: int, effort: int) -> None:
    """rosbags rejects ("size mismatch") rclpy's JointState with an empty velocity or effort: the contract's rule."""
    message = JointState(name=["a", "b", "c"], position=[1.0] * 3, velocity=[1.0] * velocity, effort=[1.0] * effort)
    with pytest.raises(Exception, match="size mismatch"):
        rosbags_read(message, "sensor_msgs/msg/JointState")


def test_known_break_empty_multiarray_data_and_the_encoder_refuses_it() -> None:
    with pytest.raises(Exception, match="size mismatch"):
        rosbags_read(Float64MultiArray(), "std_msgs/msg/Float64MultiArray")
    with pytest.raises(ContractError):
        encode(Float64MultiArray, [("episode", [])])
