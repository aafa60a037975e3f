"""The fast codecs agree with pher_msgs_py's reference codecs: same bytes out, never more accepted."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from pher_msgs_py import ContractError, JointCommand, SegmentSizes, StepRecord
from pher_msgs_py.fast_codec import CommandDecoder, DecodedStep, RawCommandCodec, RawStepCodec, StepDecoder
from pher_msgs_py.ros_messages import to_msg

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


@given(st.integers(0, 2**53), st.integers(0, 2**53), st.lists(finite, min_size=4, max_size=4))
@settings(max_examples=200, deadline=None)
def test_command_decoder_matches_the_reference(episode: int, step: int, action: list[float]) -> None:
    vector = np.asarray(action)
    decoded = CommandDecoder(4).decode(to_msg(JointCommand(episode, step, vector)))
    assert decoded is not None
    assert decoded[:2] == (episode, step) and decoded[2].tobytes() == vector.tobytes()


def test_step_decoder_matches_the_reference() -> None:
    rng = np.random.default_rng(0)
    for episode, step, flags in [
        (0, 0, (False, False, False)),
        (12, 49, (True, False, True)),
        (2**53, 2**53, (False, True, False)),
    ]:
        item = record(rng, episode, step, flags)
        decoded = StepDecoder(SIZES).decode(to_msg(item))
        assert decoded is not None and decoded.to_record().equals(item)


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
    message = to_msg(record(rng))
    data = list(message.data)
    data[-1] = 0.5  # is_success must be 0 or 1
    message.data = data
    assert StepDecoder(SIZES).decode(message) is None
    with pytest.raises(ContractError):
        StepRecord.from_msg(message, SIZES)
    assert StepDecoder(SegmentSizes(6, 3, 4)).decode(to_msg(record(rng))) is None


def test_decoded_step_round_trip() -> None:
    item = record(np.random.default_rng(2))
    assert DecodedStep.from_record(item).to_record().equals(item)
    assert DecodedStep.from_record(item).done


def _same_but_padding(ours: bytes, reference: bytes) -> bool:
    """Fast CDR leaves alignment padding uninitialised: compare every byte that deserializes to something."""
    if len(ours) != len(reference):
        return False
    differing = [i for i, (a, b) in enumerate(zip(ours, reference, strict=True)) if a != b]
    return all(ours[i] == 0 for i in differing)


def test_padding_is_the_only_difference_and_decoding_ignores_it() -> None:
    """The raw decoders compare the CDR prefix without its padding bytes, which rclpy leaves as garbage, so
    rclpy's messages take the fast path whatever their padding holds."""
    item = record(np.random.default_rng(5))
    codec = RawStepCodec(SIZES)
    reference = bytearray(serialize_message(to_msg(item)))
    mask = codec._prefix.mask  # the bytes that are padding
    for index in np.flatnonzero(mask == 0):
        reference[index] = 0xAB
    decoded = codec.decode(bytes(reference))
    assert decoded is not None and decoded.to_record().equals(item)
    assert deserialize_message(bytes(reference), Float64MultiArray).layout.dim[2].label == "observation"


@pytest.mark.parametrize("sizes", [SIZES, SegmentSizes(61, 7, 20), SegmentSizes(10, 3, 4)])
def test_raw_step_codec_writes_and_reads_the_reference_bytes(sizes: SegmentSizes) -> None:
    rng = np.random.default_rng(3)
    codec = RawStepCodec(sizes)
    for episode, step, flags in [
        (0, 0, (False, False, False)),
        (7, 49, (False, True, True)),
        (2**53, 1, (True, False, False)),
    ]:
        item = StepRecord(
            episode,
            step,
            rng.normal(size=sizes.observation),
            rng.normal(size=sizes.goal),
            rng.normal(size=sizes.goal),
            rng.uniform(-1, 1, sizes.action),
            float(rng.normal()),
            *flags,
        )
        reference = bytes(serialize_message(to_msg(item)))
        encoded = codec.encode(item)
        assert len(encoded) == len(reference)
        assert serialize_message(deserialize_message(encoded, Float64MultiArray)) == reference or _same_but_padding(
            encoded, reference
        )
        decoded = codec.decode(reference)
        assert decoded is not None and decoded.to_record().equals(item)
        assert StepRecord.from_msg(deserialize_message(codec.encode(item), Float64MultiArray), sizes).equals(item)


@given(st.integers(0, 2**53), st.integers(0, 2**53), st.lists(finite, min_size=4, max_size=4))
@settings(max_examples=100, deadline=None)
def test_raw_command_codec_matches_the_reference(episode: int, step: int, action: list[float]) -> None:
    vector = np.asarray(action)
    reference = bytes(serialize_message(to_msg(JointCommand(episode, step, vector))))
    codec = RawCommandCodec(4)
    encoded = codec.encode(episode, step, vector)
    assert _same_but_padding(encoded, reference)
    back = JointCommand.from_msg(deserialize_message(encoded, Float64MultiArray), 4)
    assert (back.episode, back.step, back.action.tobytes()) == (episode, step, vector.tobytes())
    decoded = codec.decode(reference)
    assert decoded is not None and decoded[:2] == (episode, step) and decoded[2].tobytes() == vector.tobytes()


@pytest.mark.parametrize("name", sorted(NON_CANONICAL))
def test_raw_command_codec_defers_every_bad_message(name: str) -> None:
    assert RawCommandCodec(4).decode(bytes(serialize_message(NON_CANONICAL[name]))) is None


def test_raw_step_codec_defers_bad_flags_and_other_sizes() -> None:
    rng = np.random.default_rng(4)
    message = to_msg(record(rng))
    data = list(message.data)
    data[-2] = 2.0  # truncated must be 0 or 1
    message.data = data
    assert RawStepCodec(SIZES).decode(bytes(serialize_message(message))) is None
    assert RawStepCodec(SegmentSizes(6, 3, 4)).decode(bytes(serialize_message(to_msg(record(rng))))) is None
