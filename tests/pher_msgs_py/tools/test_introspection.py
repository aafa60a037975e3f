"""Echo's rendering without DDS: plain YAML of any message, fields, --no-arr, --csv, --decode, topic globs."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from pher_msgs_py import LearnerStats, WeightsPayload
from pher_msgs_py.ros_messages import to_msg
from pher_msgs_py.tools.introspection import decode_record, dump_yaml, flatten, select_field, to_plain
from pher_msgs_py.tools.record import DEFAULT_TOPICS, topic_matches
from tests.pher_msgs_py.bag.messages import spec, step_record


def test_plain_yaml_of_a_nested_message_in_field_order() -> None:
    goal = PoseStamped()
    goal.header.frame_id = "world"
    goal.pose.position.x = 0.1 + 0.2  # full precision survives
    text = dump_yaml(to_plain(goal))
    assert text.splitlines()[:5] == ["header:", "  stamp:", "    sec: 0", "    nanosec: 0", "  frame_id: world"]
    assert yaml.safe_load(text)["pose"]["position"]["x"] == 0.1 + 0.2


def test_sequences_are_lists_and_no_arr_summarizes_them() -> None:
    state = JointState(name=["a", "b"], position=[1.0, 2.0])
    assert to_plain(state)["position"] == [1.0, 2.0]
    assert to_plain(state)["name"] == ["a", "b"]
    summarized = to_plain(state, no_arr=True)
    assert summarized["position"] == "<sequence type: double, length: 2>"
    assert summarized["effort"] == "<sequence type: double, length: 0>"
    assert summarized["name"] == "<sequence type: string, length: 2>"


def test_decode_step_record_names_every_segment_with_integer_ids() -> None:
    record = step_record(episode=3, step=2, done=True)
    decoded = decode_record(to_msg(record), "std_msgs/msg/Float64MultiArray")
    assert decoded is not None
    assert list(decoded) == ["episode", "step", "observation", "achieved_goal", "desired_goal", "action", "reward",
                             "terminated", "truncated", "is_success"]  # fmt: skip
    assert (decoded["episode"], decoded["step"], decoded["truncated"]) == (3, 2, 1)
    assert isinstance(decoded["episode"], int)
    assert decoded["observation"] == record.observation.tolist()
    text = dump_yaml(decoded)
    assert "episode: 3\n" in text
    assert "observation: [" in text  # vectors inline, so one record stays readable
    assert yaml.safe_load(text)["observation"] == record.observation.tolist()


def test_decode_step_batch_names_each_record_with_its_sim() -> None:
    """A step batch (labels <sim>/<segment>, a sim twice when its episode closes and restarts) decodes to one
    named record per entry, not to None (its labels repeat)."""
    from pher_msgs_py import JointCommand, batch

    closing, restart, other = step_record(3, 49, True), step_record(4, 0, False), step_record(7, 12, False)
    message = to_msg(batch.encode_steps([("sim_a", closing), ("sim_a", restart), ("sim_b", other)]))
    decoded = decode_record(message, "std_msgs/msg/Float64MultiArray")
    assert [(r["sim"], r["episode"], r["step"], r["truncated"]) for r in decoded] == [
        ("sim_a", 3, 49, 1), ("sim_a", 4, 0, 0), ("sim_b", 7, 12, 0)]  # fmt: skip
    assert decoded[2]["observation"] == other.observation.tolist()
    assert yaml.safe_load(dump_yaml(decoded))[1]["sim"] == "sim_a"
    commands = to_msg(batch.encode_commands([("sim_b", JointCommand(7, 12, np.array([0.5, -0.5, 0.0, 1.0])))]))
    assert decode_record(commands, "std_msgs/msg/Float64MultiArray") == [
        {"sim": "sim_b", "episode": 7, "step": 12, "action": [0.5, -0.5, 0.0, 1.0]}]  # fmt: skip


def test_decode_stats_spec_and_weights() -> None:
    stats = decode_record(to_msg(LearnerStats(updates=12, mean_q=-1.5)), "std_msgs/msg/Float64MultiArray")
    assert stats is not None and stats["updates"] == 12 and stats["mean_q"] == -1.5
    decoded_spec = decode_record(to_msg(spec()), "std_msgs/msg/String")
    assert decoded_spec == json.loads(spec().to_json())
    weights = to_msg(WeightsPayload(4, {"w": np.zeros((2, 2), dtype=np.float32)}))
    decoded_weights = decode_record(weights, "std_msgs/msg/UInt8MultiArray")
    assert decoded_weights is not None
    assert decoded_weights["manifest"]["version"] == 4
    assert decoded_weights["payload"] == "<16 bytes>"


def test_decode_returns_none_for_what_is_not_a_record() -> None:
    assert decode_record(String(data="hello"), "std_msgs/msg/String") is None
    assert decode_record(JointState(), "sensor_msgs/msg/JointState") is None


def test_select_field_walks_dicts_and_lists_and_names_what_exists() -> None:
    plain = to_plain(JointState(name=["a", "b"]))
    assert select_field(plain, "header.frame_id", "sensor_msgs/msg/JointState") == ""
    assert select_field(plain, "name.1", "sensor_msgs/msg/JointState") == "b"
    with pytest.raises(KeyError, match=r"header has no 'frame' \(available: \['stamp', 'frame_id'\]\)"):
        select_field(plain, "header.frame", "sensor_msgs/msg/JointState")


def test_csv_flattens_in_field_order() -> None:
    state = JointState(name=["a"], position=[0.5])
    state.header.stamp.sec = 4
    assert ",".join(flatten(to_plain(state))) == "4,0,,a,0.5"


@pytest.mark.parametrize(
    ("topic", "recorded"),
    [("/pher/fetch_reach_0/step", True), ("/pher/a/joint_states", True), ("/pher/learner/stats", True),
     ("/pher/a/b/step", False), ("/pher/policy/weights", False), ("/rosout", False), ("/pher/a/camera/image_raw", False)],
)  # fmt: skip
def test_default_topics(topic: str, recorded: bool) -> None:
    assert topic_matches(topic, DEFAULT_TOPICS) == recorded
