"""Every kind of malformed message raises ContractError naming the field and the violation."""

from __future__ import annotations

import array
import json
import math

import numpy as np
import pytest
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String, UInt8MultiArray

from pher_msgs_py import (
    ContractError,
    EnvSpec,
    JointCommand,
    LearnerStats,
    SegmentSizes,
    StepRecord,
    Violation,
    WeightsPayload,
)
from pher_msgs_py.ros_messages import encode, to_msg


def step_segments(**overrides: list[float]) -> list[tuple[str, list[float]]]:
    base: dict[str, list[float]] = {
        "episode": [2.0],
        "step": [5.0],
        "observation": [0.1] * 10,
        "achieved_goal": [0.2] * 3,
        "desired_goal": [0.3] * 3,
        "action": [0.0] * 4,
        "reward": [-1.0],
        "terminated": [0.0],
        "truncated": [0.0],
        "is_success": [1.0],
    }
    base.update(overrides)
    return list(base.items())


def step_message(**overrides: list[float]) -> Float64MultiArray:
    return encode(Float64MultiArray, step_segments(**overrides))


def expect(violation: Violation, field: str, call: object, *args: object) -> ContractError:
    with pytest.raises(ContractError) as info:
        call(*args)  # type: ignore[operator]
    assert info.value.violation is violation, str(info.value)
    assert info.value.field == field, str(info.value)
    assert field in str(info.value)
    return info.value


SIZES = SegmentSizes(observation=10, goal=3, action=4)


def test_valid_step_message_decodes() -> None:
    record = StepRecord.from_msg(step_message(), SIZES)
    assert (record.episode, record.step, record.is_success) == (2, 5, True)


def test_step_missing_label() -> None:
    segments = [s for s in step_segments() if s[0] != "reward"]
    expect(Violation.MISSING_LABEL, "reward", StepRecord.from_msg, encode(Float64MultiArray, segments))


def test_step_extra_label() -> None:
    segments = [*step_segments(), ("bonus", [1.0])]
    expect(Violation.EXTRA_LABEL, "bonus", StepRecord.from_msg, encode(Float64MultiArray, segments))


def test_step_labels_out_of_order() -> None:
    segments = step_segments()
    segments[2], segments[3] = segments[3], segments[2]
    expect(Violation.BAD_LAYOUT, "layout.dim", StepRecord.from_msg, encode(Float64MultiArray, segments))


def test_step_wrong_size_against_spec() -> None:
    expect(Violation.WRONG_SIZE, "observation", StepRecord.from_msg, step_message(observation=[0.0] * 9), SIZES)


def test_step_scalar_with_two_values() -> None:
    expect(Violation.WRONG_SIZE, "reward", StepRecord.from_msg, step_message(reward=[1.0, 2.0]))


def test_step_goal_sizes_disagree() -> None:
    expect(Violation.WRONG_SIZE, "desired_goal", StepRecord.from_msg, step_message(desired_goal=[0.0] * 4))


def test_step_data_longer_than_layout() -> None:
    message = step_message()
    message.data.append(1.0)
    expect(Violation.WRONG_SIZE, "data", StepRecord.from_msg, message)


def test_step_stride_is_not_the_offset() -> None:
    message = step_message()
    message.layout.dim[3].stride += 1
    expect(Violation.BAD_LAYOUT, message.layout.dim[3].label, StepRecord.from_msg, message)


def test_step_nonzero_data_offset() -> None:
    message = step_message()
    message.layout.data_offset = 1
    expect(Violation.BAD_LAYOUT, "layout.data_offset", StepRecord.from_msg, message)


@pytest.mark.parametrize("value", [2.5, -1.0, 2.0**53 + 2])
def test_step_non_integer_or_negative_id(value: float) -> None:
    violation = Violation.NON_INTEGER if value == 2.5 else Violation.OUT_OF_RANGE
    expect(violation, "episode", StepRecord.from_msg, step_message(episode=[value]))


@pytest.mark.parametrize("field", ["observation", "achieved_goal", "desired_goal", "action", "reward", "step"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_step_nan_or_inf_anywhere(field: str, bad: float) -> None:
    values = dict(step_segments())[field].copy()
    values[0] = bad
    expect(Violation.NON_FINITE, field, StepRecord.from_msg, step_message(**{field: values}))


def test_step_flag_not_zero_or_one() -> None:
    expect(Violation.BAD_FLAG, "truncated", StepRecord.from_msg, step_message(truncated=[0.5]))


def test_step_empty_segment() -> None:
    message = step_message()
    message.layout.dim[2].size = 0
    with pytest.raises(ContractError):
        StepRecord.from_msg(message)


def test_step_record_refuses_to_encode_nan() -> None:
    """to_msg must never write what from_msg rejects."""
    expect(
        Violation.NON_FINITE,
        "observation",
        StepRecord,
        1,
        1,
        np.array([np.nan]),
        np.zeros(1),
        np.zeros(1),
        np.zeros(1),
        0.0,
        False,
        False,
        False,
    )


def test_command_wrong_action_length() -> None:
    message = to_msg(JointCommand(1, 2, np.zeros(3)))
    expect(Violation.WRONG_SIZE, "action", JointCommand.from_msg, message, 4)


def test_command_missing_step() -> None:
    message = encode(Float64MultiArray, [("episode", [1.0]), ("action", [0.0] * 4)])
    expect(Violation.MISSING_LABEL, "step", JointCommand.from_msg, message)


def test_command_nan_action() -> None:
    message = encode(Float64MultiArray, [("episode", [1.0]), ("step", [0.0]), ("action", [0.0, math.nan])])
    expect(Violation.NON_FINITE, "action", JointCommand.from_msg, message)


def test_command_non_integer_step() -> None:
    message = encode(Float64MultiArray, [("episode", [1.0]), ("step", [0.25]), ("action", [0.0])])
    expect(Violation.NON_INTEGER, "step", JointCommand.from_msg, message)


def spec() -> EnvSpec:
    return EnvSpec(
        "fetch_push_0", "FetchPush-v4", 1, 25, 3, 4, ("dx", "dy", "dz", "gripper"), (-1.0,) * 4, (1.0,) * 4, 50, 0.04
    )


def test_spec_check_action_out_of_range_names_the_dimension() -> None:
    error = expect(Violation.OUT_OF_RANGE, "action", spec().check_action, np.array([0.0, 1.5, 0.0, 0.0]))
    assert "dy" in str(error)


def test_spec_check_action_wrong_size() -> None:
    expect(Violation.WRONG_SIZE, "action", spec().check_action, np.zeros(5))


def test_spec_not_json() -> None:
    expect(Violation.BAD_JSON, "data", EnvSpec.from_msg, String(data="{not json"))


def test_spec_missing_and_extra_keys() -> None:
    payload = json.loads(spec().to_json())
    del payload["dt"]
    expect(Violation.MISSING_LABEL, "dt", EnvSpec.from_json, json.dumps(payload))
    payload = json.loads(spec().to_json())
    payload["colour"] = "blue"
    expect(Violation.EXTRA_LABEL, "colour", EnvSpec.from_json, json.dumps(payload))


def test_spec_version_mismatch() -> None:
    payload = json.loads(spec().to_json())
    payload["contract_version"] = 99
    expect(Violation.VERSION_MISMATCH, "contract_version", EnvSpec.from_json, json.dumps(payload))


def test_spec_segments_contradict_sizes() -> None:
    payload = json.loads(spec().to_json())
    payload["segments"][2][1] = 24
    expect(Violation.WRONG_SIZE, "segments", EnvSpec.from_json, json.dumps(payload))


def test_spec_non_integer_size() -> None:
    payload = json.loads(spec().to_json())
    payload["observation_size"] = 2.5
    with pytest.raises(ContractError) as info:
        EnvSpec.from_json(json.dumps(payload))
    assert info.value.field in ("observation_size", "segments")


def weights() -> WeightsPayload:
    return WeightsPayload(3, {"actor.0.weight": np.ones((4, 2), np.float32), "norm.mean": np.zeros(2)})


def test_weights_corrupted_payload_fails_checksum() -> None:
    message = to_msg(weights())
    message.data[-1] ^= 0xFF
    expect(Violation.CHECKSUM, "payload", WeightsPayload.from_msg, message)


def test_weights_truncated() -> None:
    message = to_msg(weights())
    message.data = message.data[:-4]
    expect(Violation.WRONG_SIZE, "layout.dim", WeightsPayload.from_msg, message)


def test_weights_wrong_labels() -> None:
    message = to_msg(weights())
    message.layout.dim[0].label = "header"
    expect(Violation.BAD_LAYOUT, "layout.dim", WeightsPayload.from_msg, message)


def _with_manifest(edit: object) -> UInt8MultiArray:
    manifest, payload = weights().manifest_and_payload()
    document = json.loads(manifest.to_json())
    edit(document)  # type: ignore[operator]
    header = json.dumps(document).encode()
    message = UInt8MultiArray()
    message.layout.dim = [
        MultiArrayDimension(label="manifest", size=len(header), stride=0),
        MultiArrayDimension(label="payload", size=len(payload), stride=len(header)),
    ]
    message.data = array.array("B", header + payload)
    return message


def test_weights_manifest_shape_disagrees_with_bytes() -> None:
    def edit(document: dict) -> None:  # type: ignore[type-arg]
        document["tensors"][0]["shape"] = [4, 3]

    expect(Violation.BAD_LAYOUT, "tensors[0].offset", WeightsPayload.from_msg, _with_manifest(edit))


def test_weights_manifest_missing_key() -> None:
    expect(Violation.MISSING_LABEL, "version", WeightsPayload.from_msg, _with_manifest(lambda d: d.pop("version")))


def test_weights_manifest_unknown_dtype() -> None:
    def edit(document: dict) -> None:  # type: ignore[type-arg]
        document["tensors"][1]["dtype"] = "int64"

    expect(Violation.BAD_TYPE, "tensors[1]", WeightsPayload.from_msg, _with_manifest(edit))


def test_weights_manifest_not_json() -> None:
    message = to_msg(weights())
    message.data[0] = 0xFF
    expect(Violation.BAD_JSON, "manifest", WeightsPayload.from_msg, message)


def test_weights_refuse_nan_tensor() -> None:
    with pytest.raises(ContractError) as info:
        to_msg(WeightsPayload(1, {"w": np.array([np.nan], np.float32)}))
    assert info.value.violation is Violation.NON_FINITE


def test_stats_missing_and_non_integer_counter() -> None:
    message = to_msg(LearnerStats(updates=5))
    message.layout.dim = message.layout.dim[1:]
    message.data = message.data[1:]
    for dim in message.layout.dim:
        dim.stride -= 1
    expect(Violation.MISSING_LABEL, "updates", LearnerStats.from_msg, message)
    message = to_msg(LearnerStats(updates=5))
    message.data[0] = 5.5
    expect(Violation.NON_INTEGER, "updates", LearnerStats.from_msg, message)


def test_stats_inf_is_rejected_but_nan_allowed() -> None:
    message = to_msg(LearnerStats())
    index = [d.label for d in message.layout.dim].index("test_success")
    assert math.isnan(LearnerStats.from_msg(message).test_success)
    message.data[index] = math.inf
    expect(Violation.NON_FINITE, "test_success", LearnerStats.from_msg, message)
