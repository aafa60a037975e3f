"""The recorder's episode count on step batches (``/pher/<batch>/step_batch``), on real bag files: every record
that closes an episode counts, for the sim its labels name, through the fast path and the decoded one alike;
splits by episodes count them too. The rounds are those of tests/pher_msgs_py/bag/batch_rounds.py."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import Reader
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from pher_msgs_py import StepRecord, batch
from pher_msgs_py.bag import BagRecorderCore, SplitPolicy, open_bag_set
from pher_msgs_py.bag.cdr import typestore
from pher_msgs_py.bag.known_layouts import FLOAT64_MULTI_ARRAY, MAX_LAYOUTS_PER_TOPIC, KnownLayout, KnownLayouts
from pher_msgs_py.bag.recorder import STEP_TYPE, batch_closed_episodes, is_step_batch_topic, is_step_topic
from pher_msgs_py.ros_messages import to_msg
from pher_msgs_py.topics import step_batch_topic, step_topic
from tests.pher_msgs_py.bag.batch_rounds import (
    BATCH,
    CLOSED_PER_ROUND,
    DISTINCT_LAYOUTS,
    EPISODES,
    SIMS,
    batch_messages,
    rounds,
    write_batches,
    write_per_sim,
)
from tests.pher_msgs_py.bag.messages import step_record


def closed_sims(entries: list[tuple[str, StepRecord]]) -> list[str]:
    return [sim for sim, record in entries if record.done]


def test_the_rounds_close_the_episodes_they_are_said_to() -> None:
    rounds_ = rounds()
    assert [len(closed_sims(r)) for r in rounds_] == CLOSED_PER_ROUND
    assert {sim: sum(closed_sims(r).count(sim) for r in rounds_) for sim in SIMS} == EPISODES
    assert rounds_[2] == [entry for sim in SIMS for entry in rounds_[2] if entry[0] == sim]  # each sim twice
    assert [(s, r.episode, r.step, r.done) for s, r in rounds_[2]] == [
        (sim, episode, step, episode == 0) for sim in SIMS for episode, step in ((0, 2), (1, 0))
    ]
    assert len({tuple(sim for sim, _ in r) for r in rounds_}) == DISTINCT_LAYOUTS


def test_step_batches_count_every_episode_they_close_per_sim(tmp_path: Path) -> None:
    """The recorder counts episodes in step batches too, not only on /pher/<sim>/step: each closing record
    counts for its sim, as the same records on per-sim topics do (``pher.episodes`` is not empty); the batch
    id is no sim."""
    rounds_ = rounds()
    core = BagRecorderCore(tmp_path / "batches")
    write_batches(core, rounds_)
    core.close()
    per_sim = BagRecorderCore(tmp_path / "per_sim")
    write_per_sim(per_sim, rounds_)
    per_sim.close()
    assert core.counters.episodes == per_sim.counters.episodes == EPISODES
    assert BATCH not in core.counters.episodes
    bag_set = open_bag_set(tmp_path / "batches")
    assert [s.custom_data["pher.episodes"] for s in bag_set.splits] == ["sim_a=3,sim_b=3,sim_c=2"]
    # each layout is parsed once (decoded by rosbags), every later batch of that layout takes the fast path
    assert core._layouts.fast == len(rounds_) - DISTINCT_LAYOUTS
    assert core.counters.reencoded == {}


def test_split_by_episodes_counts_the_episodes_closed_in_batches(tmp_path: Path) -> None:
    """``max_episodes=2``: round 2 closes three (one per sim) and ends split 0 at once; rounds 5 and 6 close one
    and two (split 1 ends after round 6); round 8 closes two (split 2); round 9 is left in split 3."""
    rounds_ = rounds()
    core = BagRecorderCore(tmp_path / "bag", SplitPolicy(max_episodes=2))
    sent = write_batches(core, rounds_)
    core.close()
    bag_set = open_bag_set(tmp_path / "bag")
    assert bag_set.problems == []
    assert [s.message_count for s in bag_set.splits] == [3, 4, 2, 1]
    assert [s.custom_data["pher.episodes"] for s in bag_set.splits] == [
        "sim_a=1,sim_b=1,sim_c=1",
        "sim_a=1,sim_b=1,sim_c=1",
        "sim_a=1,sim_b=1",
        "",
    ]
    assert core.counters.episodes == EPISODES and core.counters.splits_closed == 4
    stored = []
    for split in sorted((tmp_path / "bag").iterdir()):
        with Reader(split) as reader:  # each split a complete bag, the batches stored as sent
            stored.extend(raw for _c, _t, raw in reader.messages())
    assert stored == sent


def test_batches_and_per_sim_steps_in_one_recording_are_counted_apart(tmp_path: Path) -> None:
    rounds_ = rounds()
    core = BagRecorderCore(tmp_path / "bag", SplitPolicy(max_episodes=4))
    write_batches(core, rounds_[:3])  # 3 closed: split 0 stays open
    for k in range(3):
        record = step_record(0, k, k == 2, seed=9)
        core.write(step_topic("sim_d"), STEP_TYPE, serialize_message(to_msg(record)), 2_000_000_000 + k)
    write_batches(core, rounds_[3:], t0=3_000_000_000)
    core.close()
    assert core.counters.episodes == {**EPISODES, "sim_d": 1}
    assert [s.custom_data["pher.episodes"] for s in open_bag_set(tmp_path / "bag").splits] == [
        "sim_a=1,sim_b=1,sim_c=1,sim_d=1",  # closed by sim_d's record, the 4th
        "sim_a=2,sim_b=2,sim_c=1",  # rounds 5, 6 (3 closed) and 8 (2 more: 5, past the limit)
        "",  # round 9
    ]
    assert is_step_batch_topic(step_batch_topic(BATCH)) and not is_step_topic(step_batch_topic(BATCH))
    assert not is_step_batch_topic(step_topic("sim_d")) and not is_step_batch_topic("/pher/x/y/step_batch")


def _learned(data: bytes) -> KnownLayout:
    layout = KnownLayout.learn(typestore().deserialize_cdr(data, FLOAT64_MULTI_ARRAY), data)
    assert layout is not None
    return layout


def test_the_fast_path_reads_the_closing_records_the_decoded_message_has() -> None:
    """Per batch, the sims of its closing records read at their byte offsets equal those read from rosbags'
    decoded message, and the rounds' own; a record with both flags set counts once; labels that name no sim
    (a plain step record on a batch topic, a prefix that is no sim id) count nothing."""
    closing = step_record(0, 2, True)
    both = dataclasses.replace(closing, terminated=True)
    bad_prefix = to_msg(batch.encode_steps([("sim_a", closing)]))
    bad_prefix.layout.dim = [
        MultiArrayDimension(label=d.label.replace("sim_a", "Sim-A"), size=d.size, stride=d.stride)
        for d in bad_prefix.layout.dim
    ]
    cases = [(data, closed_sims(r)) for data, r in zip(batch_messages(rounds()), rounds(), strict=True)]
    cases += [
        (
            bytes(serialize_message(to_msg(batch.encode_steps([("sim_b", both), ("sim_a", closing)])))),
            ["sim_b", "sim_a"],
        ),
        (bytes(serialize_message(to_msg(closing))), []),
        (bytes(serialize_message(bad_prefix)), []),
    ]
    for data, expected in cases:
        decoded = typestore().deserialize_cdr(data, FLOAT64_MULTI_ARRAY)
        assert _learned(data).batch_closed_episodes(data) == batch_closed_episodes(decoded) == expected
    open_round = bytes(serialize_message(to_msg(batch.encode_steps([("sim_a", step_record(0, 1, False))]))))
    assert _learned(open_round).batch_closed_episodes(open_round) == []
    # a per-sim record's layout has no batch records; a batch's has no unprefixed flags
    assert _learned(cases[-2][0]).batch_episode_ends == () and _learned(cases[0][0]).episode_end_offsets == ()


def test_known_layouts_keep_every_layout_of_a_batch_topic_up_to_a_bound() -> None:
    """A batch topic alternates between layouts: each stays learned (the old single layout per topic missed
    on every change); past MAX_LAYOUTS_PER_TOPIC the oldest is dropped."""
    layouts = KnownLayouts()
    topic = step_batch_topic(BATCH)
    store = typestore()
    messages = batch_messages(rounds())
    for data in messages:
        if layouts.match(topic, data) is None:
            layouts.learn(topic, FLOAT64_MULTI_ARRAY, store.deserialize_cdr(data, FLOAT64_MULTI_ARRAY), data)
    assert layouts.fast == len(messages) - DISTINCT_LAYOUTS
    assert all(layouts.match(topic, data) is not None for data in messages)
    assert layouts.match(step_batch_topic("other_batch"), messages[0]) is None

    def single(size: int) -> bytes:
        message = Float64MultiArray(data=np.zeros(size).tolist())
        message.layout.dim = [MultiArrayDimension(label="x", size=size, stride=0)]
        return bytes(serialize_message(message))

    for size in range(1, MAX_LAYOUTS_PER_TOPIC + 2):
        data = single(size)
        layouts.learn("/many", FLOAT64_MULTI_ARRAY, store.deserialize_cdr(data, FLOAT64_MULTI_ARRAY), data)
    assert layouts.match("/many", single(1)) is None  # the oldest, dropped
    assert all(layouts.match("/many", single(size)) is not None for size in range(2, MAX_LAYOUTS_PER_TOPIC + 2))
