"""known_layouts: a Float64MultiArray that matches a layout rosbags read is readable, and its closing
flags are read as from the decoded message; everything else takes the full check."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import Reader
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from pher_msgs_py import JointCommand
from pher_msgs_py.bag import BagRecorderCore
from pher_msgs_py.bag.cdr import rosbags_can_read, typestore
from pher_msgs_py.bag.known_layouts import FLOAT64_MULTI_ARRAY, KnownLayout, KnownLayouts
from pher_msgs_py.bag.recorder import STEP_TYPE, closes_episode
from pher_msgs_py.ros_messages import to_msg
from tests.pher_msgs_py.bag.messages import step_record


def learned(data: bytes) -> KnownLayout:
    layout = KnownLayout.learn(typestore().deserialize_cdr(data, FLOAT64_MULTI_ARRAY), data)
    assert layout is not None
    return layout


def wire(episode: int, step: int, done: bool, terminated: bool = False) -> bytes:
    record = replace(step_record(episode, step, done), terminated=terminated)
    return bytes(serialize_message(to_msg(record)))


def test_closing_flags_read_at_their_offsets_equal_the_decoded_messages() -> None:
    layout = learned(wire(0, 0, False))
    for done, terminated in ((False, False), (True, False), (False, True), (True, True)):
        data = wire(3, 5, done, terminated)
        assert layout.matches(data)
        decoded = typestore().deserialize_cdr(data, FLOAT64_MULTI_ARRAY)
        assert layout.closes_episode(data) == closes_episode(decoded) == (done or terminated)


def test_every_matching_byte_flip_is_still_readable_by_rosbags() -> None:
    """Soundness, byte by byte: flip each byte of a step record; whatever still matches the learned layout
    (padding and data bytes) rosbags reads, and every flip of a meaningful prefix byte is refused."""
    data = wire(1, 2, False)
    layout = learned(data)
    prefix = len(layout.prefix.data)
    matched = 0
    for index in range(len(data)):
        flipped = bytearray(data)
        flipped[index] ^= 0xFF
        if layout.matches(bytes(flipped)):
            matched += 1
            assert rosbags_can_read(bytes(flipped), FLOAT64_MULTI_ARRAY), index
        else:
            assert index < prefix and layout.prefix.mask[index], index
    padding = int((layout.prefix.mask == 0).sum())
    assert padding > 0  # the labels' alignment: the test covers skipped bytes, not only the doubles
    assert matched == (len(data) - prefix) + padding


def test_other_layouts_and_lengths_do_not_match() -> None:
    layout = learned(wire(0, 0, False))
    data = wire(0, 1, False)
    command = bytes(serialize_message(to_msg(JointCommand(0, 0, np.zeros(4)))))
    empty = bytes(serialize_message(Float64MultiArray()))
    for other in (data[:-8], data + b"\0" * 8, command, empty, data[:-1]):
        assert not layout.matches(other)


def test_a_nonzero_data_offset_is_not_learned() -> None:
    message = Float64MultiArray(data=[1.0, 2.0])
    message.layout.dim = [MultiArrayDimension(label="x", size=2, stride=0)]
    message.layout.data_offset = 1
    data = bytes(serialize_message(message))
    assert KnownLayout.learn(typestore().deserialize_cdr(data, FLOAT64_MULTI_ARRAY), data) is None


def test_layouts_are_kept_per_topic_and_only_for_float64_multi_arrays() -> None:
    layouts = KnownLayouts()
    step, command = wire(0, 0, False), bytes(serialize_message(to_msg(JointCommand(0, 0, np.zeros(4)))))
    store = typestore()
    layouts.learn("/a/step", FLOAT64_MULTI_ARRAY, store.deserialize_cdr(step, FLOAT64_MULTI_ARRAY), step)
    layouts.learn("/a/cmd", "std_msgs/msg/String", store.deserialize_cdr(step, FLOAT64_MULTI_ARRAY), step)
    assert layouts.match("/a/step", wire(2, 3, True)) is not None
    assert layouts.match("/a/step", command) is None
    assert layouts.match("/a/cmd", step) is None  # not a Float64MultiArray topic: never learned
    assert layouts.match("/b/step", step) is None
    assert layouts.fast == 1


def test_the_recorder_stores_the_same_bytes_and_still_reencodes_what_rosbags_cannot_read(tmp_path: Path) -> None:
    """The fast path keeps the slow path's output: after a topic's layout is learned, a message on the same topic
    that rosbags cannot read as sent (an empty Float64MultiArray from rclpy) is still re-encoded, and the
    episodes counted through the fast path are the ones the records close."""
    core = BagRecorderCore(tmp_path / "bag")
    sent = [wire(e, k, k == 3) for e in range(3) for k in range(4)]
    empty = bytes(serialize_message(Float64MultiArray()))
    assert not rosbags_can_read(empty, STEP_TYPE)
    for t, data in enumerate([*sent, empty, sent[0]]):
        core.write("/pher/sim_a/step", STEP_TYPE, data, 10 + t)
    core.close()
    assert core.counters.reencoded == {"/pher/sim_a/step": 1}
    assert core.counters.episodes == {"sim_a": 3}
    with Reader(tmp_path / "bag" / "split_0000") as reader:
        stored = [raw for _c, _t, raw in reader.messages()]
    assert stored[: len(sent)] == sent and stored[-1] == sent[0]
    assert stored[len(sent)] != empty and rosbags_can_read(stored[len(sent)], STEP_TYPE)
