"""Property-based round trips of every record through its message type and through CDR bytes, bit-exact."""

from __future__ import annotations

from hypothesis import given, settings
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Float64MultiArray, String, UInt8MultiArray

from pher_msgs_py import EnvSpec, JointCommand, LearnerStats, PolicyStats, StepRecord, WeightsPayload
from pher_msgs_py.ros_messages import to_msg
from tests.pher_msgs_py import strategies

settings.register_profile("contract", max_examples=150, deadline=None)
settings.load_profile("contract")


def through_cdr(message: object, message_type: type) -> object:
    return deserialize_message(serialize_message(message), message_type)


@given(strategies.step_records())
def test_step_record_round_trip_is_bit_exact(record: StepRecord) -> None:
    message = to_msg(record)
    assert StepRecord.from_msg(message).equals(record)
    decoded = StepRecord.from_msg(through_cdr(message, Float64MultiArray), record.sizes)
    assert decoded.equals(record)


@given(strategies.joint_commands)
def test_joint_command_round_trip_is_bit_exact(command: JointCommand) -> None:
    decoded = JointCommand.from_msg(through_cdr(to_msg(command), Float64MultiArray), command.action.size)
    assert (decoded.episode, decoded.step) == (command.episode, command.step)
    assert decoded.action.tobytes() == command.action.tobytes()


@given(strategies.env_specs())
def test_env_spec_round_trip_is_exact(spec: EnvSpec) -> None:
    assert EnvSpec.from_msg(through_cdr(to_msg(spec), String)) == spec


@given(strategies.weights_payloads())
def test_weights_round_trip_is_bit_exact(payload: WeightsPayload) -> None:
    assert WeightsPayload.from_msg(through_cdr(to_msg(payload), UInt8MultiArray)).equals(payload)


@given(strategies.learner_stats)
def test_learner_stats_round_trip_is_bit_exact(stats: LearnerStats) -> None:
    assert LearnerStats.from_msg(through_cdr(to_msg(stats), Float64MultiArray)).equals(stats)


@given(strategies.policy_stats)
def test_policy_stats_round_trip_is_bit_exact(stats: PolicyStats) -> None:
    assert PolicyStats.from_msg(through_cdr(to_msg(stats), Float64MultiArray)).equals(stats)


def test_largest_exact_ids_survive() -> None:
    """Ids up to 2**53 are exact in float64; the codec must not round them."""
    import numpy as np

    record = StepRecord(2**53, 2**53 - 1, np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1), 0.0, False, False, False)
    decoded = StepRecord.from_msg(to_msg(record))
    assert (decoded.episode, decoded.step) == (2**53, 2**53 - 1)
