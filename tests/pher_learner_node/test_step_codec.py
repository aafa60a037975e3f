"""StepCodec: the fast step decode (policy and learner) and command encode, against the contract codecs."""

from __future__ import annotations

import array
from dataclasses import replace

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Float64MultiArray

from pher_learner_node.step_codec import BatchCodec, StepCodec
from pher_msgs_py import ContractError, JointCommand, StepRecord, batch
from pher_msgs_py.ros_messages import to_msg
from tests.pher_learner_node.policy.test_core import _bad_messages, record, spec


def test_codec_slices_what_the_record_holds() -> None:
    codec = StepCodec(spec("train_0"))
    rec = record(5, 7)
    view = codec.decode(to_msg(rec), 1.5)
    assert (view.episode, view.step, view.done, view.received_s) == (5, 7, False, 1.5)
    assert view.observation.tobytes() == rec.observation.tobytes()
    assert view.desired_goal.tobytes() == rec.desired_goal.tobytes()
    assert codec.decode(to_msg(record(5, 50, done=True)), 0.0).done


def test_command_bytes_equal_the_contract_codec() -> None:
    codec = StepCodec(spec("train_0"))
    action = np.array([0.5, -0.25, 1.0, -1.0])
    ours = codec.command(9, 3, action)
    reference = to_msg(JointCommand(9, 3, action))
    assert bytes(ours.data) == bytes(reference.data)
    assert [(d.label, d.size, d.stride) for d in ours.layout.dim] == [
        (d.label, d.size, d.stride) for d in reference.layout.dim
    ]
    decoded = JointCommand.from_msg(ours, 4)
    assert (decoded.episode, decoded.step) == (9, 3)


@pytest.mark.parametrize(
    "name", ["good", "wrong_label", "nan", "fractional_episode", "short", "other_sizes", "bad_flag"]
)
def test_fast_record_decode_equals_the_contract_codec(name: str) -> None:
    """StepCodec.record (the learner's fast path) accepts and rejects exactly what StepRecord.from_msg does."""
    messages = _bad_messages()
    bad_flag = to_msg(record(1, 2))
    values = np.frombuffer(bad_flag.data, dtype=np.float64).copy()
    values[-2] = 0.5
    bad_flag.data = array.array("d", values.tobytes())
    messages["bad_flag"] = bad_flag
    codec = StepCodec(spec("train_0"))
    message = messages[name]
    try:
        expected = StepRecord.from_msg(message, spec("train_0").sizes)
    except ContractError as error:
        with pytest.raises(ContractError) as raised:
            codec.record(message)
        assert str(raised.value) == str(error)
    else:
        assert codec.record(message).equals(expected)


@pytest.mark.parametrize("name", ["good", "wrong_label", "nan", "fractional_episode", "short", "other_sizes"])
def test_serialized_decode_equals_the_message_decode(name: str) -> None:
    """The policy's raw subscription: StepCodec.decode of the CDR bytes gives the same view as of the message,
    and the same ContractError for every bad record."""
    codec = StepCodec(spec("train_0"))
    message = _bad_messages()[name]
    raw = serialize_message(message)
    try:
        expected = codec.decode(message, 2.0)
    except ContractError as error:
        with pytest.raises(ContractError) as raised:
            codec.decode(raw, 2.0)
        assert str(raised.value) == str(error)
    else:
        view = codec.decode(raw, 2.0)
        assert (view.episode, view.step, view.done, view.received_s) == (expected.episode, expected.step,
                                                                         expected.done, 2.0)  # fmt: skip
        assert view.observation.tobytes() == expected.observation.tobytes()
        assert view.desired_goal.tobytes() == expected.desired_goal.tobytes()


def test_command_bytes_deserialize_to_the_command_message() -> None:
    codec = StepCodec(spec("train_0"))
    action = np.array([0.5, -0.25, 1.0, -1.0])
    decoded = JointCommand.from_msg(deserialize_message(codec.command_bytes(9, 3, action), Float64MultiArray), 4)
    assert (decoded.episode, decoded.step, decoded.action.tobytes()) == (9, 3, action.tobytes())


def test_batch_codec_joins_sims_by_spec_and_rejects_batches_naming_others() -> None:
    """BatchCodec: sims join as their specs arrive; a batch naming a sim not joined is rejected whole."""
    specs = [replace(spec(f"sim_{i}"), batch="sims_b0") for i in range(2)]
    codec = BatchCodec("sims_b0")
    with pytest.raises(ValueError, match="served by batch"):
        codec.add(replace(spec("other"), batch="sims_b1"))
    codec.add(specs[0])
    records = [(s.sim_id, record(1, 3, seed=i)) for i, s in enumerate(specs)]
    raw = serialize_message(to_msg(batch.encode_steps(records)))
    with pytest.raises(ContractError, match="not in this batch"):
        codec.records(raw)
    codec.add(specs[1])
    codec.add(specs[1])  # a respawned sim's spec again: no change
    decoded = codec.records(raw)
    assert [sim for sim, _ in decoded] == ["sim_0", "sim_1"]
    assert all(d.to_record().equals(r) for (_, d), (_, r) in zip(decoded, records, strict=True))
    command = codec.command_bytes([("sim_1", 4, 3, np.full(4, 0.5))])
    [(sim_id, decoded_command)] = batch.decode_commands(deserialize_message(command, Float64MultiArray))
    assert (sim_id, decoded_command.episode, decoded_command.step) == ("sim_1", 4, 3)
