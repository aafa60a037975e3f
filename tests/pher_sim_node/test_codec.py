"""The fast codecs agree with pher_msgs_py's reference codecs: same bytes out, never more accepted."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import serialize_message
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from pher_msgs_py import ContractError, JointCommand, SegmentSizes, StepRecord
from pher_sim_node.codec import CommandDecoder, CommandEncoder, DecodedStep, StepDecoder, StepEncoder

SIZES = SegmentSizes(observation=5, goal=3, action=4)
finite = st.floats(min_value=-1e300, max_value=1e300, allow_nan=False, allow_infinity=False)


def record(
    rng: np.random.Generator, episode: int = 3, step: int = 7, flags: tuple[bool, bool, bool] = (False, True, False)
) -> StepRecord:
    return StepRecord(
        episode,
        step,
        rng.normal(size=5),
        rng.normal(size=3),
        rng.normal(size=3),
        rng.uniform(-1, 1, 4),
        float(rng.normal()),
        *flags,
    )


@pytest.mark.parametrize("flags", [(False, False, False), (True, False, True), (False, True, False)])
def test_step_encoder_writes_the_reference_bytes(flags: tuple[bool, bool, bool]) -> None:
    rng = np.random.default_rng(0)
    for episode, step in [(0, 0), (12, 49), (2**53, 2**53)]:
        item = record(rng, episode, step, flags)
        assert serialize_message(StepEncoder(SIZES).encode(item)) == serialize_message(item.to_msg())
        decoded = StepDecoder(SIZES).decode(item.to_msg())
        assert decoded is not None and decoded.to_record().equals(item)


@given(st.integers(0, 2**53), st.integers(0, 2**53), st.lists(finite, min_size=4, max_size=4))
@settings(max_examples=200, deadline=None)
def test_command_codecs_match_the_reference(episode: int, step: int, action: list[float]) -> None:
    vector = np.asarray(action)
    reference = JointCommand(episode, step, vector).to_msg()
    assert serialize_message(CommandEncoder(4).encode(episode, step, vector)) == serialize_message(reference)
    decoded = CommandDecoder(4).decode(reference)
    assert decoded is not None
    assert decoded[:2] == (episode, step) and decoded[2].tobytes() == vector.tobytes()


def _message(
    labels: list[str], sizes: list[int], strides: list[int], data: list[float], data_offset: int = 0
) -> Float64MultiArray:
    message = Float64MultiArray()
    message.layout.dim = [
        MultiArrayDimension(label=l, size=s, stride=o) for l, s, o in zip(labels, sizes, strides, strict=True)
    ]
    message.layout.data_offset = data_offset
    message.data = data
    return message


NON_CANONICAL = {
    "nan": _message(["episode", "step", "action"], [1, 1, 4], [0, 1, 2], [0, 0, float("nan"), 0, 0, 0]),
    "inf_id": _message(["episode", "step", "action"], [1, 1, 4], [0, 1, 2], [float("inf"), 0, 0, 0, 0, 0]),
    "fraction": _message(["episode", "step", "action"], [1, 1, 4], [0, 1, 2], [0, 0.5, 0, 0, 0, 0]),
    "negative": _message(["episode", "step", "action"], [1, 1, 4], [0, 1, 2], [-1, 0, 0, 0, 0, 0]),
    "too_big_id": _message(["episode", "step", "action"], [1, 1, 4], [0, 1, 2], [2.0**54, 0, 0, 0, 0, 0]),
    "short": _message(["episode", "step", "action"], [1, 1, 3], [0, 1, 2], [0, 0, 0, 0, 0]),
    "extra_data": _message(["episode", "step", "action"], [1, 1, 4], [0, 1, 2], [0, 0, 0, 0, 0, 0, 0]),
    "stride": _message(["episode", "step", "action"], [1, 1, 4], [0, 0, 2], [0, 0, 0, 0, 0, 0]),
    "label": _message(["episode", "Step", "action"], [1, 1, 4], [0, 1, 2], [0, 0, 0, 0, 0, 0]),
    "offset": _message(["episode", "step", "action"], [1, 1, 4], [0, 1, 2], [0, 0, 0, 0, 0, 0], data_offset=1),
    "empty": Float64MultiArray(),
}


@pytest.mark.parametrize("name", sorted(NON_CANONICAL))
def test_command_decoder_defers_every_bad_message_to_the_reference(name: str) -> None:
    message = NON_CANONICAL[name]
    assert CommandDecoder(4).decode(message) is None
    with pytest.raises(ContractError):
        JointCommand.from_msg(message, 4)


def test_step_decoder_rejects_bad_flags_and_sizes() -> None:
    rng = np.random.default_rng(1)
    message = record(rng).to_msg()
    data = list(message.data)
    data[-1] = 0.5  # is_success must be 0 or 1
    message.data = data
    assert StepDecoder(SIZES).decode(message) is None
    with pytest.raises(ContractError):
        StepRecord.from_msg(message, SIZES)
    assert StepDecoder(SegmentSizes(6, 3, 4)).decode(record(rng).to_msg()) is None


def test_decoded_step_round_trip() -> None:
    item = record(np.random.default_rng(2))
    assert DecodedStep.from_record(item).to_record().equals(item)
    assert DecodedStep.from_record(item).done
