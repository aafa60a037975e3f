"""BagRecorderCore and the reader, without DDS: round trips through rosbags' own Reader, splits, timestamps."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.rosbag2 import Reader

from pher_msgs_py.bag import BagError, BagRecorderCore, NotABagError, SplitPolicy, open_bag_set
from pher_msgs_py.bag.cdr import import_message_class, rosbags_can_read, typestore
from pher_msgs_py.bag.recorder import STEP_TYPE
from pher_msgs_py.ros_messages import to_msg
from pher_msgs_py.tools.introspection import to_plain
from tests.pher_msgs_py.bag.messages import every_recorded_type, step_record


def same_message(a: object, b: object) -> bool:
    """Field-by-field equality, exact for floats, NaN equal to NaN (repr of the plain form)."""
    return repr(to_plain(a)) == repr(to_plain(b))


def _write_episodes(core: BagRecorderCore, sims: list[str], episodes: int, steps: int, t0: int = 1_000) -> int:
    """Interleave the sims' step records (and one command per step); returns the number of messages written."""
    t = t0
    written = 0
    for episode in range(episodes):
        for k in range(steps + 1):
            for sim in sims:
                record = step_record(episode, k, k == steps, seed=len(sim))
                core.write(f"/pher/{sim}/step", STEP_TYPE, serialize_message(to_msg(record)), t)
                t += 1_000
                written += 1
    return written


def test_every_recorded_type_reads_back_with_rosbags_reader_and_both_deserializers(tmp_path: Path) -> None:
    """Each message is read by rosbags' own Reader and decoded by rosbags and by rclpy to the original."""
    cases = every_recorded_type()
    core = BagRecorderCore(tmp_path / "bag")
    for t, (topic, msgtype, message) in enumerate(cases):
        core.write(topic, msgtype, serialize_message(message), 10 + t)
    core.close()
    expected = {topic: (msgtype, message) for topic, msgtype, message in cases}
    seen = set()
    with Reader(tmp_path / "bag" / "split_0000") as reader:
        assert reader.message_count == len(cases)
        for connection, _t, raw in reader.messages():
            msgtype, original = expected[connection.topic]
            assert connection.msgtype == msgtype
            typestore().deserialize_cdr(raw, msgtype)  # raises if rosbags cannot read it
            decoded = deserialize_message(raw, import_message_class(msgtype))
            assert same_message(decoded, original), connection.topic
            seen.add(connection.topic)
    assert seen == set(expected)
    metadata = yaml.safe_load((tmp_path / "bag" / "split_0000" / "metadata.yaml").read_text())
    info = metadata["rosbag2_bagfile_information"]
    assert (info["version"], info["storage_identifier"]) == (9, "mcap")
    assert {
        t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]
    } == dict.fromkeys(expected, 1)


def test_only_bytes_rosbags_cannot_read_are_reencoded(tmp_path: Path) -> None:
    """Readable wire bytes are stored as-is; the Fast CDR empty-float64-sequence shapes are re-encoded."""
    core = BagRecorderCore(tmp_path / "bag")
    wire = {}
    for t, (topic, msgtype, message) in enumerate(every_recorded_type()):
        wire[topic] = serialize_message(message)
        core.write(topic, msgtype, wire[topic], 10 + t)
    core.close()
    with Reader(tmp_path / "bag" / "split_0000") as reader:
        stored = {c.topic: raw for c, _t, raw in reader.messages()}
    for topic, raw in stored.items():
        readable = rosbags_can_read(wire[topic], next(m for t, m, _ in every_recorded_type() if t == topic))
        assert (raw == wire[topic]) == readable, topic
        assert (topic in core.counters.reencoded) == (not readable), topic
    assert "/pher/sim_a/step" not in core.counters.reencoded
    assert "/pher/js_2_1_0/joint_states" in core.counters.reencoded  # JointState, empty effort: rclpy pads it


def test_splits_every_n_episodes_each_a_complete_bag(tmp_path: Path) -> None:
    core = BagRecorderCore(tmp_path / "bag", SplitPolicy(max_episodes=3))
    total = _write_episodes(core, ["sim_a", "sim_b"], episodes=4, steps=2)
    core.close()
    splits = sorted((tmp_path / "bag").iterdir())
    assert [s.name for s in splits] == ["split_0000", "split_0001", "split_0002"]
    counts = []
    for split in splits:
        with Reader(split) as reader:  # every split is a valid bag on its own
            counts.append(reader.message_count)
    # Messages in order: episode e, step k = 0..2, sims a then b (6 per episode); episodes close at
    # messages 6e+5 (a) and 6e+6 (b). The 3rd close is message 11 (a, ep 1), the 6th message 18 (b, ep 2).
    assert counts == [11, 18 - 11, 24 - 18]
    assert sum(counts) == total == 24
    bag_set = open_bag_set(tmp_path / "bag")
    assert bag_set.problems == []
    assert [s.custom_data["pher.episodes"] for s in bag_set.splits] == [
        "sim_a=2,sim_b=1",
        "sim_a=1,sim_b=2",
        "sim_a=1,sim_b=1",
    ]


def test_splits_by_size(tmp_path: Path) -> None:
    record = serialize_message(to_msg(step_record(0, 1, False)))
    core = BagRecorderCore(tmp_path / "bag", SplitPolicy(max_bytes=10 * len(record)))
    for t in range(25):
        core.write("/pher/sim_a/step", STEP_TYPE, record, 100 + t)
    core.close()
    assert [s.message_count for s in open_bag_set(tmp_path / "bag").splits] == [10, 10, 5]


def test_timestamps_strictly_increase_and_keep_arrival_order(tmp_path: Path) -> None:
    core = BagRecorderCore(tmp_path / "bag")
    for k, t in enumerate([500, 500, 400, 900]):
        core.write("/pher/sim_a/step", STEP_TYPE, serialize_message(to_msg(step_record(0, k, False))), t)
    core.close()
    messages = list(open_bag_set(tmp_path / "bag").messages())
    assert [m.t_ns for m in messages] == [500, 501, 502, 900]
    steps = [deserialize_message(m.cdr, import_message_class(STEP_TYPE)).data[1] for m in messages]
    assert steps == [0.0, 1.0, 2.0, 3.0]


def test_refuses_a_non_empty_directory(tmp_path: Path) -> None:
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "other.txt").write_text("x")
    with pytest.raises(BagError, match="not empty"):
        BagRecorderCore(tmp_path / "bag")


@pytest.mark.parametrize("value", [0, -1, 1.5, True])
def test_split_policy_rejects_bad_limits(value: object) -> None:
    with pytest.raises(ValueError, match="max_episodes"):
        SplitPolicy(max_episodes=value)  # type: ignore[arg-type]


def test_not_a_bag(tmp_path: Path) -> None:
    with pytest.raises(NotABagError, match="does not exist"):
        open_bag_set(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(NotABagError, match=r"neither metadata\.yaml"):
        open_bag_set(tmp_path / "empty")


def test_a_single_rosbag2_directory_is_a_one_split_bag(tmp_path: Path) -> None:
    core = BagRecorderCore(tmp_path / "bag")
    _write_episodes(core, ["sim_a"], episodes=1, steps=2)
    core.close()
    bag_set = open_bag_set(tmp_path / "bag" / "split_0000")
    assert [s.message_count for s in bag_set.splits] == [3]


def test_rosbags_anyreader_reads_all_splits_with_the_definitions_stored_in_the_bag(tmp_path: Path) -> None:
    """An independent reader script would use rosbags.highlevel.AnyReader; it needs the msgdefs we wrote."""
    from rosbags.highlevel import AnyReader

    core = BagRecorderCore(tmp_path / "bag", SplitPolicy(max_episodes=1))
    total = _write_episodes(core, ["sim_a"], episodes=3, steps=2)
    core.close()
    splits = sorted((tmp_path / "bag").iterdir())
    assert len(splits) == 3
    with AnyReader(splits) as reader:
        decoded = [reader.deserialize(raw, c.msgtype) for c, _t, raw in reader.messages()]
    assert len(decoded) == total
    assert [d.layout.dim[0].label for d in decoded] == ["episode"] * total
    assert [int(d.data[1]) for d in decoded] == [0, 1, 2] * 3


def test_append_continues_after_existing_splits_and_refuses_foreign_files(tmp_path: Path) -> None:
    """A respawned recorder (run_stack's supervisor) keeps the killed run's splits and numbers on."""
    first = BagRecorderCore(tmp_path / "bag", SplitPolicy(max_episodes=1))
    _write_episodes(first, ["sim_a"], episodes=2, steps=1)
    first.write("/pher/sim_a/step", STEP_TYPE, serialize_message(to_msg(step_record(2, 0, False))), 10**9)
    # killed here: split_0002 stays open
    second = BagRecorderCore(tmp_path / "bag", SplitPolicy(max_episodes=1), append=True)
    _write_episodes(second, ["sim_a"], episodes=1, steps=1, t0=2 * 10**9)
    second.close()
    assert sorted(p.name for p in (tmp_path / "bag").iterdir()) == [f"split_000{i}" for i in range(4)]
    bag_set = open_bag_set(tmp_path / "bag")
    assert [s.path.name for s in bag_set.splits] == ["split_0000", "split_0001", "split_0003"]
    assert [str(p).split(":")[0] for p in bag_set.problems] == ["split_0002"]
    (tmp_path / "bag" / "notes.txt").write_text("x")
    with pytest.raises(BagError, match=r"holds \['notes.txt'\]"):
        BagRecorderCore(tmp_path / "bag", append=True)
