"""Training from bags of step batches: the same episodes and counters as the same records on per-sim topics."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from pher_learner_node.learner.bag_ingest import IngestResult, episodes_from_bags
from pher_msgs_py import SegmentSizes, StepRecord, batch
from pher_msgs_py.bag import BagRecorderCore, SplitPolicy
from pher_msgs_py.bag.recorder import STEP_TYPE, is_step_topic
from pher_msgs_py.batch_codec import RawStepBatchCodec
from pher_msgs_py.ros_messages import to_msg
from pher_msgs_py.tools.record import DEFAULT_TOPICS, topic_matches
from pher_msgs_py.topics import spec_topic, step_batch_topic, step_topic
from tests.pher_msgs_py.bag.messages import spec, step_record

BATCH = "fetch_push_b0"
SIMS = ("sim_a", "sim_b", "sim_c")
SIZES = SegmentSizes(observation=10, goal=3, action=4)  # those of messages.spec() and messages.step_record()
STEPS = 5  # messages.spec().max_episode_steps
RECORD_VALUES = 2 + 10 + 3 + 3 + 4 + 4  # the doubles of one record of SIZES
SPEC_TYPE = "std_msgs/msg/String"

Round = list[tuple[str, StepRecord]]


def rounds() -> list[Round]:
    """Two episodes of every sim in lockstep rounds, as a batch process publishes them (see pher_msgs_py.batch)."""
    out: list[Round] = [[(sim, step_record(0, 0, False, seed=i)) for i, sim in enumerate(SIMS)]]
    for episode in range(2):
        for k in range(1, STEPS + 1):
            done = k == STEPS
            current = [(sim, step_record(episode, k, done, seed=i)) for i, sim in enumerate(SIMS)]
            if done and episode == 0:  # each closing record and the next episode's step 0 in one round
                current = [
                    entry for i, sim in enumerate(SIMS)
                    for entry in ((sim, step_record(0, k, True, seed=i)), (sim, step_record(1, 0, False, seed=i)))
                ]  # fmt: skip
            out.append(current)
            if k == 2:
                out.append(list(current))  # the whole round republished (the process timed out waiting)
            if episode == 1 and k == 3:
                out.append([current[1]])  # sim_b alone republished: a layout of its own
    return out


def _write_specs(core: BagRecorderCore, batch_id: str) -> None:
    for t, sim in enumerate(SIMS):
        message = to_msg(dataclasses.replace(spec(sim), batch=batch_id))
        core.write(spec_topic(sim), SPEC_TYPE, serialize_message(message), 1 + t)


def record_per_sim(directory: Path, rounds_: list[Round], with_spec: bool) -> None:
    """Every record on its sim's own /pher/<sim>/step, in the rounds' order."""
    core = BagRecorderCore(directory)
    if with_spec:
        _write_specs(core, "")
    t = 100
    for entries in rounds_:
        for sim, record in entries:
            t += 1
            core.write(step_topic(sim), STEP_TYPE, serialize_message(to_msg(record)), t)
    core.close()


def record_batches(
    directory: Path, rounds_: list[Round], with_spec: bool, extra: dict[int, bytes] | None = None
) -> None:
    """One /pher/<batch>/step_batch message per round, written alternately by the fast and the reference codec;
    ``extra[i]``: raw bytes written on the batch topic before round ``i``. Several splits (by size)."""
    codec = RawStepBatchCodec([(sim, SIZES) for sim in SIMS])
    index = {sim: i for i, sim in enumerate(SIMS)}
    core = BagRecorderCore(directory, SplitPolicy(max_bytes=4000))
    if with_spec:
        _write_specs(core, BATCH)
    topic = step_batch_topic(BATCH)
    for i, entries in enumerate(rounds_):
        if extra is not None and i in extra:
            core.write(topic, STEP_TYPE, extra[i], 100 + 2 * i)
        if i % 2:
            data = codec.encode([(index[sim], record) for sim, record in entries])
        else:
            data = serialize_message(to_msg(batch.encode_steps(entries)))
        core.write(topic, STEP_TYPE, data, 101 + 2 * i)
    core.close()


def assert_same_ingest(from_batches: IngestResult, per_sim: IngestResult) -> None:
    assert [(e.sim_id, e.episode_id) for e in from_batches.episodes] == [
        (e.sim_id, e.episode_id) for e in per_sim.episodes
    ]
    for a, b in zip(from_batches.episodes, per_sim.episodes, strict=True):
        assert a.episode.equals(b.episode), (a.sim_id, a.episode_id)
    assert from_batches.counters == per_sim.counters
    assert (from_batches.republished_ignored, from_batches.sim_restarts) == (
        per_sim.republished_ignored, per_sim.sim_restarts)  # fmt: skip
    assert from_batches.problems == per_sim.problems == []


@pytest.mark.parametrize("with_spec", [True, False], ids=["with_specs", "batches_only"])
def test_step_batches_yield_the_episodes_of_per_sim_step_topics(tmp_path: Path, with_spec: bool) -> None:
    rounds_ = rounds()
    record_batches(tmp_path / "batches", rounds_, with_spec)
    record_per_sim(tmp_path / "per_sim", rounds_, with_spec)
    assert len(list((tmp_path / "batches").iterdir())) >= 2  # episodes straddle split boundaries
    from_batches = episodes_from_bags([tmp_path / "batches"])
    per_sim = episodes_from_bags([tmp_path / "per_sim"])
    assert_same_ingest(from_batches, per_sim)
    assert sorted((e.sim_id, e.episode_id) for e in from_batches.episodes) == [(s, e) for s in SIMS for e in (0, 1)]
    assert all(e.episode.steps == STEPS for e in from_batches.episodes)
    assert from_batches.republished_ignored == len(SIMS) * 2 + 1  # two whole rounds and sim_b once
    assert from_batches.step_records == per_sim.step_records == sum(len(r) for r in rounds_)
    assert from_batches.malformed_records == per_sim.malformed_records == 0
    if with_spec:
        assert sorted(from_batches.specs) == list(SIMS) and from_batches.specs["sim_a"].batch == BATCH


def test_a_malformed_batch_is_counted_and_feeds_none_of_its_records(tmp_path: Path) -> None:
    rounds_ = rounds()
    wrong_size = StepRecord(1, 3, [0.0] * 9, [0.0] * 3, [0.0] * 3, [0.0] * 4, 0.0, False, False, False)
    nan = to_msg(batch.encode_steps([(SIMS[0], rounds_[9][0][1]), (SIMS[1], rounds_[9][1][1])]))
    values = np.asarray(nan.data)
    values[RECORD_VALUES + 2] = np.nan  # sim_b's observation[0]
    nan.data = values.tolist()
    bad = {
        # sim_a's record is valid, but sim_c's observation has 9 values where its spec says 10
        3: serialize_message(to_msg(batch.encode_steps([(SIMS[0], rounds_[3][0][1]), (SIMS[2], wrong_size)]))),
        # a sim that no spec of this batch names
        5: serialize_message(to_msg(batch.encode_steps([(SIMS[0], rounds_[5][0][1]), ("sim_x", rounds_[5][1][1])]))),
        # a plain step record (unprefixed labels) on the batch topic
        7: serialize_message(to_msg(rounds_[7][0][1])),
        # a non-finite value in sim_b's record
        9: serialize_message(nan),
    }
    record_batches(tmp_path / "batches", rounds_, with_spec=True, extra=bad)
    record_per_sim(tmp_path / "per_sim", rounds_, with_spec=True)
    from_batches = episodes_from_bags([tmp_path / "batches"])
    per_sim = episodes_from_bags([tmp_path / "per_sim"])
    assert from_batches.malformed_records == len(bad)
    assert from_batches.step_records == per_sim.step_records + len(bad)  # a malformed batch counts as one record
    assert_same_ingest(from_batches, per_sim)  # none of their (valid) records reached the assembler


def test_step_batch_and_per_sim_step_topics_are_told_apart(tmp_path: Path) -> None:
    """A bag with a batch and a sim on its own topic: each record is read once, from the topic that carries it."""
    rounds_ = rounds()
    core = BagRecorderCore(tmp_path / "mixed")
    _write_specs(core, BATCH)
    alone = dataclasses.replace(spec("sim_d"), max_episode_steps=STEPS)
    core.write(spec_topic("sim_d"), SPEC_TYPE, serialize_message(to_msg(alone)), 10)
    t = 100
    for entries in rounds_:
        core.write(
            step_batch_topic(BATCH), STEP_TYPE, serialize_message(to_msg(batch.encode_steps(entries))), t := t + 1
        )
    for k in range(STEPS + 1):
        record = step_record(0, k, k == STEPS, seed=7)
        core.write(step_topic("sim_d"), STEP_TYPE, serialize_message(to_msg(record)), t := t + 1)
    core.close()
    result = episodes_from_bags([tmp_path / "mixed"])
    assert sorted((e.sim_id, e.episode_id) for e in result.episodes) == sorted(
        [(s, e) for s in SIMS for e in (0, 1)] + [("sim_d", 0)]
    )
    assert result.step_records == sum(len(r) for r in rounds_) + STEPS + 1 and result.malformed_records == 0
    assert not is_step_topic(step_batch_topic(BATCH)) and is_step_topic(step_topic("sim_d"))


def test_the_recorder_records_batches_by_default() -> None:
    assert topic_matches("/pher/fetch_push_b0/step_batch", DEFAULT_TOPICS)
    assert topic_matches("/pher/fetch_push_b0/command_batch", DEFAULT_TOPICS)
    assert not topic_matches("/pher/fetch_push_b0/step_batch", ("/pher/*/step",))  # a pattern of their own
