"""``to_msg`` builds the rclpy message of each record field for field, and only weights are signed.

The records encode to plain data (``LabelledArray``, JSON); these checks pin which ``std_msgs`` type each
becomes and that the message decodes back to the same record (the wire bytes themselves are pinned by
test_roundtrip, test_rosbags_compat and test_fast_codec).
"""

from __future__ import annotations

import numpy as np
import pytest
from std_msgs.msg import Float32MultiArray, Float64MultiArray, String, UInt8MultiArray

from pher_msgs_py import JointCommand, PolicyStats, WeightsPayload, labelled
from pher_msgs_py.ros_messages import encode, host_counts_to_msg, ros_array, to_msg
from pher_msgs_py.stats import host_counts_from_msg
from tests.pher_msgs_py.bag.messages import spec, step_record


def test_each_record_becomes_its_std_msgs_type_and_decodes_back() -> None:
    record = step_record(2, 5, True)
    assert isinstance(to_msg(record), Float64MultiArray)
    assert type(record).from_msg(to_msg(record)).equals(record)
    command = JointCommand(2, 5, np.array([0.5, -0.25]))
    assert JointCommand.from_msg(to_msg(command)).action.tolist() == [0.5, -0.25]
    assert isinstance(to_msg(spec()), String) and type(spec()).from_msg(to_msg(spec())) == spec()
    weights = WeightsPayload(3, {"w": np.arange(4, dtype=np.float32)})
    message = to_msg(weights, b"k" * 32, "run")
    assert isinstance(message, UInt8MultiArray) and [d.label for d in message.layout.dim][-1] == "hmac_sha256"
    assert WeightsPayload.from_msg(message, b"k" * 32, "run").version == 3
    stats = PolicyStats(7, 2, 2, 0, 5, 1.4, float("nan"), 0.5)
    assert isinstance(to_msg(stats), Float64MultiArray) and PolicyStats.from_msg(to_msg(stats)).equals(stats)


def test_the_data_type_picks_the_message_type() -> None:
    assert isinstance(ros_array(labelled.encode([("a", [1.5])])), Float64MultiArray)
    float32 = encode(Float32MultiArray, [("a", [1.5, 2.0]), ("b", [3.0])])
    assert isinstance(float32, Float32MultiArray)
    assert [(d.label, d.size, d.stride) for d in float32.layout.dim] == [("a", 2, 0), ("b", 1, 2)]
    assert labelled.decode(float32, "R", [("a", 2), ("b", 1)])["a"].tolist() == [1.5, 2.0]
    with pytest.raises(ValueError, match="int64"):
        ros_array(labelled.LabelledArray(labelled.Layout(()), np.zeros(1, dtype=np.int64)))


def test_only_weights_are_signed_and_host_counts_round_trip() -> None:
    with pytest.raises(TypeError, match="StepRecord"):
        to_msg(step_record(0, 0, False), b"k" * 32)  # type: ignore[call-overload]
    counts = {"host_a": 3, "host_b": 0}
    assert host_counts_from_msg(host_counts_to_msg(counts)) == counts
    assert host_counts_from_msg(host_counts_to_msg({})) == {}
