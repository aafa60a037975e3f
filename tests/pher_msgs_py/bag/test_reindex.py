"""``pher-bag reindex``: unclosed, truncated and damaged splits are recovered; intact splits are never touched.

Real files written by the recorder core (the ``mcap`` library, a CRC per chunk), damaged the way a crash or a
bad disk does, then recovered, read back through rosbags, and compared bit for bit with what was written.
"""

from __future__ import annotations

import hashlib
import random
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.records import Message
from rclpy.serialization import serialize_message

from pher_learner_node.learner.bag_ingest import episodes_from_bags
from pher_msgs_py.bag import BagRecorderCore, SplitNotClosedError, SplitPolicy, open_bag_set
from pher_msgs_py.bag.recorder import STEP_TYPE
from pher_msgs_py.bag.reindex import (
    OPCODE_CHUNK,
    RECORD_FRAME,
    McapScan,
    RecoveryStatus,
    _chunk_records,
    _records,
    reindex,
)
from pher_msgs_py.ros_messages import to_msg
from tests.pher_msgs_py.bag.messages import step_record

TOPIC = "/pher/sim_a/step"
STEPS = 6  # steps 0..5 per episode


def _write(directory: Path, episodes: int, close: bool, chunk_bytes: int = 3_000, per_split: int = 4) -> list[bytes]:
    """Record ``episodes`` episodes of sim_a (``per_split`` per split); returns every message's CDR bytes."""
    core = BagRecorderCore(directory, SplitPolicy(max_episodes=per_split), chunk_bytes=chunk_bytes, chunk_period_s=60)
    written, t = [], 1_000
    for episode in range(episodes):
        for k in range(STEPS):
            cdr = serialize_message(to_msg(step_record(episode, k, k == STEPS - 1)))
            core.write(TOPIC, STEP_TYPE, cdr, t, sequence=len(written) + 1)
            written.append(cdr)
            t += 1_000
    if close:
        core.close()
    else:
        assert core._writer is not None
        core._writer.flush()  # what the chunk period does in a live recorder: the rest is on disk
    return written


def _digests(directory: Path) -> dict[str, str]:
    return {
        str(p.relative_to(directory)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(directory.rglob("*"))
        if p.is_file()
    }


def _recovered_cdr(directory: Path) -> list[bytes]:
    bag_set = open_bag_set(directory)
    assert not bag_set.problems, bag_set.problems
    return [m.cdr for m in bag_set.messages()]


def _chunk_offsets(mcap: Path) -> list[tuple[int, int]]:
    """(offset, length) of every Chunk record of a file."""
    scan = McapScan()
    with mcap.open("rb") as handle:
        handle.seek(8)
        return [
            (o, RECORD_FRAME + len(b)) for o, op, b in _records(handle, mcap.stat().st_size, scan) if op == OPCODE_CHUNK
        ]


def _chunks_with_counts(mcap: Path, size: int) -> list[tuple[int, int, int]]:
    """(offset, length, messages) of every Chunk record of an intact file."""
    scan = McapScan()
    with mcap.open("rb") as handle:
        handle.seek(8)
        return [
            (o, RECORD_FRAME + len(b), sum(isinstance(r, Message) for r in _chunk_records(b)))
            for o, op, b in _records(handle, size, scan)
            if op == OPCODE_CHUNK
        ]


def test_unclosed_split_of_a_killed_recorder_is_recovered_and_the_closed_one_untouched(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    written = _write(bag, episodes=6, close=False)  # split_0000 closed (4 episodes), split_0001 open (2)
    (problem,) = open_bag_set(bag).problems
    assert isinstance(problem, SplitNotClosedError)
    assert "pher-bag reindex" in str(problem) and "recovers" in str(problem)
    closed_before = _digests(bag / "split_0000")
    report = reindex(bag)
    assert [s.status for s in report.splits] == [RecoveryStatus.INTACT, RecoveryStatus.RECOVERED]
    recovered = report.splits[1]
    assert (recovered.messages_recovered, recovered.messages_lost, recovered.bytes_lost) == (2 * STEPS, 0, 0)
    assert _digests(bag / "split_0000") == closed_before, "an intact split was modified"
    assert _recovered_cdr(bag) == written  # bit for bit, in order
    assert report.incomplete_episodes == []
    # the recovered split is an ordinary closed one now: counted episodes, and a second reindex does nothing
    assert open_bag_set(bag).splits[1].custom_data["pher.episodes"] == "sim_a=2"
    after = _digests(bag)
    assert [s.status for s in reindex(bag).splits] == [RecoveryStatus.INTACT, RecoveryStatus.INTACT]
    assert _digests(bag) == after
    assert (bag / "split_0001" / "split_0001.mcap.orig").is_file(), "the original file is kept"


@pytest.mark.parametrize("seed", range(6))
def test_split_truncated_at_a_random_byte_recovers_its_intact_prefix(tmp_path: Path, seed: int) -> None:
    bag = tmp_path / "bag"
    written = _write(bag, episodes=8, close=True)  # two closed splits of 4 episodes (24 messages) each
    mcap = bag / "split_0001" / "split_0001.mcap"
    data = mcap.read_bytes()
    cut = random.Random(seed).randrange(9, len(data))
    original = tmp_path / "original.mcap"
    original.write_bytes(data)
    mcap.write_bytes(data[:cut])
    report = reindex(bag)
    split = report.splits[1]
    assert split.status is RecoveryStatus.RECOVERED
    recovered = _recovered_cdr(bag)
    # the recovered messages are exactly a prefix of what was written to split_0001, bit for bit
    second = written[24:]
    assert recovered[:24] == written[:24]
    tail = recovered[24:]
    assert tail == second[: len(tail)]
    # exactly the messages of the chunks wholly before the cut are recovered
    whole = [n for o, length, n in _chunks_with_counts(original, len(data)) if o + length <= cut]
    assert split.messages_recovered == len(tail) == sum(whole)
    assert split.bytes_lost == (cut - split.unreadable_from if split.unreadable_from is not None else 0)
    # the split was closed: its metadata.yaml says how many messages it held, so the loss count is exact
    assert len(tail) + split.messages_lost == len(second)
    episodes = episodes_from_bags([bag], strict=True)  # what train_local --from-bag reads
    stored = {e.episode_id for e in episodes.episodes}
    assert set(range(4)) <= stored
    assert len(tail) // STEPS <= len(stored) - 4 <= len(tail) // STEPS + 1
    incomplete = {(e.sim_id, e.episode) for e in report.incomplete_episodes}
    if len(tail) % STEPS:
        assert incomplete == {("sim_a", 4 + len(tail) // STEPS)}, report.incomplete_episodes


def test_flipped_byte_inside_a_chunk_skips_that_chunk_only(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    written = _write(bag, episodes=8, close=True, chunk_bytes=1_500)
    mcap = bag / "split_0001" / "split_0001.mcap"
    chunks = _chunk_offsets(mcap)
    assert len(chunks) >= 4, chunks
    offset, length = chunks[2]
    data = bytearray(mcap.read_bytes())
    data[offset + length - 40] ^= 0x01  # a message byte inside the chunk's content
    mcap.write_bytes(bytes(data))
    (problem,) = open_bag_set(bag).problems
    assert "corrupt" in str(problem) and "pher-bag reindex" in str(problem)
    report = reindex(bag)
    split = report.splits[1]
    assert split.status is RecoveryStatus.RECOVERED
    (damaged,) = split.damaged_chunks
    assert damaged.offset == offset and damaged.record_bytes == length and "CRC32" in damaged.reason
    assert split.bytes_lost == length
    recovered = _recovered_cdr(bag)
    # exactly the damaged chunk's messages are missing (counted from its message index), the others load
    assert len(recovered) + damaged.messages == len(written) and damaged.messages > 0
    assert split.messages_lost == damaged.messages
    assert set(recovered) <= set(written)
    assert recovered == [m for m in written if m in set(recovered)]
    assert report.incomplete_episodes, "the skipped messages leave an episode incomplete, and it is named"
    text = subprocess.run(
        [sys.executable, "-m", "pher_msgs_py.tools.bag", "info", str(bag)], capture_output=True, text=True
    )
    assert text.returncode == 0, text.stderr


def test_cli_reindex_reports_the_loss_then_info_and_episodes_use_the_split(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    _write(bag, episodes=6, close=False)
    mcap = bag / "split_0001" / "split_0001.mcap"
    offset, length = _chunk_offsets(mcap)[-1]
    mcap.write_bytes(mcap.read_bytes()[: offset + length // 2])  # the killed split's last chunk is cut in half
    info = subprocess.run(
        [sys.executable, "-m", "pher_msgs_py.tools.bag", "info", str(bag)], capture_output=True, text=True
    )
    assert info.returncode == 1 and "split_0001: not closed" in info.stdout and "reindex" in info.stdout
    result = subprocess.run(
        [sys.executable, "-m", "pher_msgs_py.tools.bag", "reindex", str(bag)], capture_output=True, text=True
    )
    assert result.returncode == 0, result.stderr
    assert "split_0000: intact, not touched" in result.stdout
    assert "split_0001: recovered" in result.stdout
    assert f"lost {length // 2} bytes" in result.stdout  # the half chunk, its messages counted
    assert "episodes incomplete in the bag: 1" in result.stdout and "sim_a episode 5" in result.stdout
    info = subprocess.run(
        [sys.executable, "-m", "pher_msgs_py.tools.bag", "info", str(bag)], capture_output=True, text=True
    )
    assert info.returncode == 0, info.stderr
    episodes = subprocess.run(
        [sys.executable, "-m", "pher_learner_node.learner.bag_cli", "episodes", str(bag)],
        capture_output=True,
        text=True,
    )
    assert episodes.returncode == 0 and "sim_a: 5 episodes" in episodes.stdout, episodes.stdout


def test_a_file_that_is_no_mcap_is_reported_unrecoverable_and_left_alone(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    _write(bag, episodes=6, close=False)
    mcap = bag / "split_0001" / "split_0001.mcap"
    mcap.write_bytes(b"not an mcap file at all")
    report = reindex(bag)
    assert report.splits[1].status is RecoveryStatus.UNRECOVERABLE and "bad magic" in report.splits[1].reason
    assert mcap.read_bytes() == b"not an mcap file at all"


def test_a_recovered_split_of_step_batches_counts_their_episodes_per_sim(tmp_path: Path) -> None:
    """reindex counts episodes in step batches too, not only on /pher/<sim>/step, so a recovered split of step
    batches has its ``pher.episodes`` per sim (and ``pher-bag info`` shows them)."""
    from tests.pher_msgs_py.bag.batch_rounds import EPISODES, rounds, write_batches

    bag = tmp_path / "bag"
    core = BagRecorderCore(bag, chunk_bytes=3_000, chunk_period_s=60)
    write_batches(core, rounds())
    assert core._writer is not None
    core._writer.flush()  # killed before closing: the split has no metadata yet
    report = reindex(bag)
    assert [s.status for s in report.splits] == [RecoveryStatus.RECOVERED]
    expected = ",".join(f"{sim}={n}" for sim, n in sorted(EPISODES.items()))
    assert open_bag_set(bag).splits[0].custom_data["pher.episodes"] == expected
