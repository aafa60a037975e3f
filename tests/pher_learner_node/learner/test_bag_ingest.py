"""Training from bags: recorded episodes are bit-identical to the ones assembled live from the same stream."""

from __future__ import annotations

import dataclasses
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from std_msgs.msg import Float64MultiArray

from pher_learner_node.learner.bag_ingest import BagIngestError, episodes_from_bags
from pher_learner_node.learner.episode_assembly import AssembledEpisode, DropReason, EpisodeAssembler
from pher_msgs_py import SegmentSizes, StepRecord
from pher_msgs_py.bag import BagRecorderCore, SplitPolicy
from pher_msgs_py.bag.recorder import STEP_TYPE
from pher_msgs_py.ros_messages import to_msg
from tests.harness.processes import NodeProcess, spin_until
from tests.pher_msgs_py.bag.messages import spec, step_record
from tests.pher_msgs_py.tools.test_record import sent_counts

SIMS = ("sim_a", "sim_b")
SIZES = SegmentSizes(observation=10, goal=3, action=4)


class LiveLearnerStream:
    """What ``learner_node._on_step`` does with each live record (written out here, independently of bag_ingest)."""

    def __init__(self, expected_steps: int) -> None:
        self.assembler = EpisodeAssembler(expected_steps=expected_steps)
        self.episodes: list[AssembledEpisode] = []
        self.last: dict[str, StepRecord] = {}
        self.republished_ignored = 0

    def on_step(self, sim_id: str, message: Float64MultiArray, sizes: SegmentSizes | None) -> None:
        record = StepRecord.from_msg(message, sizes)
        last = self.last.get(sim_id)
        if last is not None and (last.episode, last.step) == (record.episode, record.step) and last.equals(record):
            self.republished_ignored += 1
            return
        self.last[sim_id] = record
        episode = self.assembler.add(sim_id, record)
        if episode is not None:
            self.episodes.append(episode)


@pytest.mark.dds
def test_bag_episodes_are_bit_identical_to_the_live_ones(
    ros_node: Node, spawn: Callable[..., NodeProcess], tmp_path: Path
) -> None:
    """Record a live stream (with a gap and a republish) while assembling it live; ingest; compare."""
    live = LiveLearnerStream(expected_steps=5)
    received = {sim: 0 for sim in SIMS}

    def listener(sim: str) -> Callable[[Float64MultiArray], None]:
        def callback(message: Float64MultiArray) -> None:
            received[sim] += 1
            live.on_step(sim, message, SIZES)

        return callback

    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    for sim in SIMS:
        ros_node.create_subscription(Float64MultiArray, f"/pher/{sim}/step", listener(sim), qos)
    recorder = spawn(
        [sys.executable, "-m", "pher_msgs_py.tools.record", str(tmp_path / "bag"), "--split-episodes", "3",
         "--discovery-period", "0.2"],
        "recorder",
    )  # fmt: skip
    publisher = spawn(
        [sys.executable, "-m", "tests.pher_msgs_py.tools.stack_publisher", "--sims", ",".join(SIMS), "--episodes", "4",
         "--steps", "5", "--rate", "200", "--faults", "--wait-subscribers", "2", "--wait-others", "1", "--seed", "11"],
        "stack_publisher",
    )  # fmt: skip
    spin_until(ros_node, lambda: publisher.returncode is not None, timeout=60)
    sent = sent_counts(publisher)
    assert spin_until(ros_node, lambda: all(received[s] == sent[f"/pher/{s}/step"] for s in SIMS), timeout=10)
    recorder.send(signal.SIGINT)
    assert recorder.wait(20) == 0, recorder.log()
    live.assembler.flush()
    live_episodes = live.episodes

    result = episodes_from_bags([tmp_path / "bag"])
    assert result.problems == []
    assert sorted(result.specs) == list(SIMS)
    assert result.step_records == sum(sent[f"/pher/{s}/step"] for s in SIMS)
    # the faults: sim_a's episode 1 has a gap (dropped), its episode 2 a republished step (ignored)
    assert sorted((e.sim_id, e.episode_id) for e in live_episodes) == [
        ("sim_a", 0), ("sim_a", 2), ("sim_a", 3), ("sim_b", 0), ("sim_b", 1), ("sim_b", 2), ("sim_b", 3)
    ]  # fmt: skip
    assert live.assembler.counters.dropped[DropReason.OUT_OF_ORDER] == 1 and live.republished_ignored == 1
    from_bag = {(e.sim_id, e.episode_id): e.episode for e in result.episodes}
    assert sorted(from_bag) == sorted((e.sim_id, e.episode_id) for e in live_episodes)
    for item in live_episodes:
        assert item.episode.equals(from_bag[(item.sim_id, item.episode_id)]), (item.sim_id, item.episode_id)
    assert result.counters == live.assembler.counters
    assert result.republished_ignored == live.republished_ignored == 1
    assert len(list((tmp_path / "bag").iterdir())) >= 2  # episodes of the two sims straddle split boundaries


def _record(
    directory: Path, episodes: int, steps: int = 5, episodes_per_split: int = 1, with_spec: bool = True
) -> None:
    """sim_a's episodes of ``steps`` steps; its spec (max_episode_steps 5) first."""
    core = BagRecorderCore(directory, SplitPolicy(max_episodes=episodes_per_split))
    if with_spec:
        core.write("/pher/sim_a/spec", "std_msgs/msg/String", serialize_message(to_msg(spec())), 1)
    for episode in range(episodes):
        for k in range(steps + 1):
            message = serialize_message(to_msg(step_record(episode, k, k == steps)))
            core.write("/pher/sim_a/step", STEP_TYPE, message, 10 + 100 * episode + k)
    core.close()


def test_killed_or_corrupt_splits_are_skipped_and_listed(tmp_path: Path) -> None:
    _record(tmp_path / "bag", episodes=3)
    (tmp_path / "bag" / "split_0001" / "metadata.yaml").unlink()  # as after SIGKILL
    result = episodes_from_bags([tmp_path / "bag"])
    assert [e.episode_id for e in result.episodes] == [0, 2]
    assert len(result.problems) == 1 and "split_0001: not closed (recorder killed?)" in result.problems[0]
    with pytest.raises(BagIngestError, match="split_0001: not closed"):
        episodes_from_bags([tmp_path / "bag"], strict=True)


def test_spec_sizes_are_enforced_and_violations_counted(tmp_path: Path) -> None:
    core = BagRecorderCore(tmp_path / "bag")
    core.write("/pher/sim_a/spec", "std_msgs/msg/String", serialize_message(to_msg(spec())), 1)  # observation 10
    wrong = StepRecord(0, 0, [0.0] * 9, [0.0] * 3, [0.0] * 3, [0.0] * 4, 0.0, False, False, False)
    core.write("/pher/sim_a/step", STEP_TYPE, serialize_message(to_msg(wrong)), 2)
    core.close()
    result = episodes_from_bags([tmp_path / "bag"])
    assert (result.malformed_records, result.step_records, result.episodes) == (1, 1, [])


def test_expected_steps_come_from_the_spec_as_live_unless_given(tmp_path: Path) -> None:
    _record(tmp_path / "five", episodes=2, steps=5)
    assert len(episodes_from_bags([tmp_path / "five"]).episodes) == 2
    other = episodes_from_bags([tmp_path / "five"], expected_steps=4)
    assert other.episodes == [] and other.counters.dropped[DropReason.INCOMPLETE] == 2
    _record(tmp_path / "three", episodes=2, steps=3)  # shorter than the spec's max_episode_steps = 5
    assert episodes_from_bags([tmp_path / "three"]).counters.dropped[DropReason.INCOMPLETE] == 2
    assert len(episodes_from_bags([tmp_path / "three"], expected_steps=3).episodes) == 2
    _record(tmp_path / "steps_only", episodes=2, steps=3, with_spec=False)  # a bag of /pher/*/step alone
    assert len(episodes_from_bags([tmp_path / "steps_only"]).episodes) == 2


def test_republish_and_respawn_are_handled_as_live(tmp_path: Path) -> None:
    core = BagRecorderCore(tmp_path / "bag")
    t = iter(range(1, 1000))
    core.write("/pher/sim_a/spec", "std_msgs/msg/String", serialize_message(to_msg(spec())), next(t))
    for k in range(6):
        for _ in range(2 if k == 0 else 1):  # step 0 republished (the sim timed out waiting for a command)
            core.write("/pher/sim_a/step", STEP_TYPE, serialize_message(to_msg(step_record(0, k, k == 5))), next(t))
    for k in range(3):  # episode 1 is cut short: the sim crashes and is respawned with another seed
        core.write("/pher/sim_a/step", STEP_TYPE, serialize_message(to_msg(step_record(1, k, False))), next(t))
    respawned = dataclasses.replace(spec(), seed=4)
    core.write("/pher/sim_a/spec", "std_msgs/msg/String", serialize_message(to_msg(respawned)), next(t))
    for k in range(6):  # the respawned sim numbers its episodes from 0 again
        message = serialize_message(to_msg(step_record(0, k, k == 5, seed=9)))
        core.write("/pher/sim_a/step", STEP_TYPE, message, next(t))
    core.close()
    result = episodes_from_bags([tmp_path / "bag"])
    assert [e.episode_id for e in result.episodes] == [0, 0]
    assert (result.republished_ignored, result.sim_restarts) == (1, 1)
    assert result.counters.dropped[DropReason.INCOMPLETE] == 1
    assert result.counters.dropped[DropReason.DUPLICATE] == 0
    assert result.specs["sim_a"].seed == 4


def test_several_bags_are_assembled_separately(tmp_path: Path) -> None:
    _record(tmp_path / "one", episodes=2)
    _record(tmp_path / "two", episodes=1)
    result = episodes_from_bags([tmp_path / "one", tmp_path / "two"])
    # the same (sim, episode 0) in two bags is two recordings, not a duplicate
    assert [e.episode_id for e in result.episodes] == [0, 1, 0]
    assert result.counters.stored == 3


def test_clear_errors_for_unusable_input(tmp_path: Path) -> None:
    with pytest.raises(BagIngestError, match="no bag paths"):
        episodes_from_bags([])
    with pytest.raises(BagIngestError, match=r"missing: not a bag: does not exist"):
        episodes_from_bags([tmp_path / "missing"])
    core = BagRecorderCore(tmp_path / "specs_only")
    core.write("/pher/sim_a/spec", "std_msgs/msg/String", serialize_message(to_msg(spec())), 1)
    core.close()
    with pytest.raises(BagIngestError, match="no step records to train from"):
        episodes_from_bags([tmp_path / "specs_only"])


@pytest.mark.dds
def test_recorded_run_of_the_real_sim_node_trains_the_same_episodes(
    ros_node: Node, spawn: Callable[..., NodeProcess], tmp_path: Path
) -> None:
    """The real pher_sim_node (FetchReach-v4, MuJoCo), driven through RosGoalEnv, recorded by pher-record."""
    import numpy as np

    from pher_msgs_py import topics
    from pher_sim_node.gym_client import RosGoalEnv
    from tests.harness.processes import executor_for, wait_for_publishers

    sim_id, episodes, steps = "fetch_reach_0", 3, 10
    step_topic = topics.step_topic(sim_id)
    sim = spawn(
        [sys.executable, "-m", "pher_sim_node", "--ros-args", "-p", "env_id:=FetchReach-v4", "-p", f"sim_id:={sim_id}",
         "-p", f"max_episode_steps:={steps}", "-p", "seed:=5"],
        "sim",
    )  # fmt: skip
    recorder = spawn(
        [sys.executable, "-m", "pher_msgs_py.tools.record", str(tmp_path / "bag"), "--split-episodes", "1",
         "--discovery-period", "0.2"],
        "recorder",
    )  # fmt: skip
    executor: Any = executor_for(ros_node)
    live = LiveLearnerStream(expected_steps=steps)
    live_episodes = live.episodes

    def on_step(message: Float64MultiArray) -> None:
        live.on_step(sim_id, message, None)

    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    ros_node.create_subscription(Float64MultiArray, step_topic, on_step, qos)
    wait_for_publishers(ros_node, [topics.spec_topic(sim_id), step_topic], 60.0, [sim, recorder])

    def recorder_receives() -> bool:
        # a subscription in the graph is not yet a matched DDS reader: wait for data to flow (the sim republishes
        # its current step every step_timeout_s while nobody commands it, and the spec is latched)
        log = recorder.log()
        return f"first message on {step_topic}" in log and f"first message on {topics.spec_topic(sim_id)}" in log

    assert spin_until(ros_node, recorder_receives, 30.0), recorder.log()
    env = RosGoalEnv(sim_id, context=ros_node.context)
    rng = np.random.default_rng(3)
    try:
        # reset() without a seed adopts the sim's first (seed 5) episode. reset(seed=s) would re-announce the spec
        # (its seed changes), which the learner treats as a respawn; whether that spec arrives before or after the
        # new episode's step 0 is a race between two topics (reported to the lead), so it is avoided here.
        for _episode in range(episodes):
            env.reset()
            done = False
            while not done:
                _obs, _reward, terminated, truncated, _info = env.step(rng.uniform(-1, 1, size=4))
                done = terminated or truncated
                executor.spin_once(timeout_sec=0.0)
    finally:
        env.close()
    assert spin_until(ros_node, lambda: len(live_episodes) == episodes, 10.0)
    recorder.send(signal.SIGINT)
    assert recorder.wait(20) == 0, recorder.log()

    result = episodes_from_bags([tmp_path / "bag"])
    assert result.specs[sim_id].env_id == "FetchReach-v4"
    assert [e.episode.steps for e in live_episodes] == [steps] * episodes
    from_bag = {(e.sim_id, e.episode_id): e.episode for e in result.episodes}
    assert sorted(from_bag) == sorted((e.sim_id, e.episode_id) for e in live_episodes)
    for item in live_episodes:
        assert item.episode.equals(from_bag[(item.sim_id, item.episode_id)]), item.episode_id
    assert result.counters.stored == live.assembler.counters.stored == episodes
    assert len([p for p in (tmp_path / "bag").iterdir()]) >= episodes  # one split per episode
