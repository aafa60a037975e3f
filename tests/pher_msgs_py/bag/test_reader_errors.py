"""A killed recorder's open split, truncated and corrupted splits: clear errors naming the file, others still load."""

from __future__ import annotations

from pathlib import Path

import pytest
from rclpy.serialization import serialize_message

from pher_msgs_py.bag import BagRecorderCore, CorruptSplitError, SplitNotClosedError, SplitPolicy, open_bag_set
from pher_msgs_py.bag.recorder import CHECKSUM_FILE, STEP_TYPE
from pher_msgs_py.ros_messages import to_msg
from tests.pher_msgs_py.bag.messages import step_record


def _three_closed_splits(directory: Path) -> None:
    core = BagRecorderCore(directory, SplitPolicy(max_episodes=1))
    t = 1_000
    for episode in range(3):
        for k in range(6):
            core.write("/pher/sim_a/step", STEP_TYPE, serialize_message(to_msg(step_record(episode, k, k == 5))), t)
            t += 1_000
    core.close()


def test_open_split_of_a_killed_recorder_is_reported_and_the_closed_ones_load(tmp_path: Path) -> None:
    core = BagRecorderCore(tmp_path / "bag", SplitPolicy(max_episodes=1))
    for k in range(6):
        core.write("/pher/sim_a/step", STEP_TYPE, serialize_message(to_msg(step_record(0, k, k == 5))), 10 + k)
    core.write("/pher/sim_a/step", STEP_TYPE, serialize_message(to_msg(step_record(1, 0, False))), 100)
    # no close(): like SIGKILL, split_0001 never gets its metadata.yaml
    bag_set = open_bag_set(tmp_path / "bag")
    assert [s.path.name for s in bag_set.splits] == ["split_0000"]
    assert len(list(bag_set.messages())) == 6
    assert len(bag_set.problems) == 1
    problem = bag_set.problems[0]
    assert isinstance(problem, SplitNotClosedError)
    assert str(problem).startswith("split_0001: not closed (recorder killed?)")


@pytest.mark.parametrize("with_checksums", [True, False], ids=["our_checksums", "foreign_bag"])
def test_truncated_storage_file_names_the_file(tmp_path: Path, with_checksums: bool) -> None:
    """Caught by our checksum file, or (a bag without it) by rosbags' MCAP reader; either way named."""
    _three_closed_splits(tmp_path / "bag")
    if not with_checksums:
        for checksums in (tmp_path / "bag").glob(f"*/{CHECKSUM_FILE}"):
            checksums.unlink()
    mcap = tmp_path / "bag" / "split_0001" / "split_0001.mcap"
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    bag_set = open_bag_set(tmp_path / "bag")
    assert [s.path.name for s in bag_set.splits] == ["split_0000", "split_0002"]
    assert len(list(bag_set.messages())) == 12
    (problem,) = bag_set.problems
    assert isinstance(problem, CorruptSplitError)
    assert str(problem).startswith("split_0001: corrupt or truncated:")
    assert str(mcap) in str(problem)


def test_corrupted_chunk_fails_that_split_only(tmp_path: Path) -> None:
    """rosbags writes chunks without CRC; the recorder's checksum file is what catches flipped bytes."""
    _three_closed_splits(tmp_path / "bag")
    mcap = tmp_path / "bag" / "split_0002" / "split_0002.mcap"
    data = bytearray(mcap.read_bytes())
    data[len(data) // 3 : len(data) // 3 + 64] = b"\xff" * 64
    mcap.write_bytes(bytes(data))
    bag_set = open_bag_set(tmp_path / "bag")
    messages = list(bag_set.messages())
    assert len(bag_set.problems) == 1, [m.t_ns for m in messages]
    assert str(bag_set.problems[0]).startswith("split_0002: corrupt or truncated:")
    assert "CRC32" in str(bag_set.problems[0])
    assert len(messages) == 12
    assert {m.split.name for m in messages} == {"split_0000", "split_0001"}


@pytest.mark.parametrize("text", ["{{{ not yaml", "just a string", "rosbag2_bagfile_information: {}"])
def test_unreadable_metadata_names_the_file(tmp_path: Path, text: str) -> None:
    _three_closed_splits(tmp_path / "bag")
    (tmp_path / "bag" / "split_0000" / "metadata.yaml").write_text(text)
    bag_set = open_bag_set(tmp_path / "bag")
    assert [s.path.name for s in bag_set.splits] == ["split_0001", "split_0002"]
    (problem,) = bag_set.problems
    assert "split_0000: corrupt or truncated:" in str(problem)
    assert "metadata.yaml" in str(problem)


def test_missing_storage_file(tmp_path: Path) -> None:
    _three_closed_splits(tmp_path / "bag")
    (tmp_path / "bag" / "split_0001" / "split_0001.mcap").unlink()
    (problem,) = open_bag_set(tmp_path / "bag").problems
    assert "split_0001.mcap: storage file listed in metadata.yaml is missing" in str(problem)
