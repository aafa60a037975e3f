"""pher-bag info on real bags of step batches: the episodes per sim include those closed inside batches, under
the sims their labels name, whether the recorder counted them (``pher.episodes``) or info counts them from the
records (a split without that count, as another recorder writes it). Rounds: tests/pher_msgs_py/bag/batch_rounds.py."""

from __future__ import annotations

from pathlib import Path

import yaml
from rclpy.serialization import serialize_message

from pher_msgs_py.bag import BagRecorderCore, SplitPolicy, open_bag_set
from pher_msgs_py.bag.recorder import STEP_TYPE
from pher_msgs_py.ros_messages import to_msg
from pher_msgs_py.tools.bag import episodes_per_sim
from pher_msgs_py.topics import step_batch_topic, step_topic
from tests.pher_msgs_py.bag.batch_rounds import BATCH, EPISODES, rounds, write_batches
from tests.pher_msgs_py.bag.messages import step_record
from tests.pher_msgs_py.tools.test_bag_cli import run_bag

EXPECTED = {**EPISODES, "sim_d": 1}
EPISODE_LINES = "".join(f"  {sim}: {count}\n" for sim, count in sorted(EXPECTED.items()))


def record_batches_and_a_sim(directory: Path) -> None:
    """The rounds of batch fetch_push_b0 (split by episodes: 4 splits), then sim_d's one episode on its own topic."""
    core = BagRecorderCore(directory, SplitPolicy(max_episodes=2))
    write_batches(core, rounds())
    for k in range(3):
        record = step_record(0, k, k == 2, seed=9)
        core.write(step_topic("sim_d"), STEP_TYPE, serialize_message(to_msg(record)), 4_000_000_000 + k)
    core.close()


def drop_episode_counts(directory: Path) -> None:
    """Remove the recorder's ``pher.episodes`` from every split's metadata (a bag another recorder wrote)."""
    for metadata in directory.glob("split_*/metadata.yaml"):
        document = yaml.safe_load(metadata.read_text())
        document["rosbag2_bagfile_information"]["custom_data"] = None
        metadata.write_text(yaml.safe_dump(document))


def test_info_counts_the_episodes_closed_in_step_batches_per_sim(tmp_path: Path) -> None:
    """info lists the episodes closed in step batches per sim, beside sim_d's from its own step topic."""
    record_batches_and_a_sim(tmp_path / "bag")
    result = run_bag("info", str(tmp_path / "bag"))
    assert result.returncode == 0, result.stderr
    out = result.stdout
    assert "Splits:            4 readable, 0 not" in out  # split by the batches' episodes (see test_recorder_batch)
    assert f"Topic: {step_batch_topic(BATCH)} | Type: std_msgs/msg/Float64MultiArray | Count: 10 |" in out
    episodes = out.split("Episodes per sim")[1].split("Splits:")[0]
    assert episodes.partition("\n")[2] == EPISODE_LINES  # sim_a: 3, sim_b: 3, sim_c: 2, sim_d: 1
    assert BATCH not in episodes


def test_info_counts_batch_episodes_from_the_records_when_the_recorder_did_not(tmp_path: Path) -> None:
    record_batches_and_a_sim(tmp_path / "bag")
    drop_episode_counts(tmp_path / "bag")
    bag_set = open_bag_set(tmp_path / "bag")
    assert [s.custom_data for s in bag_set.splits] == [{}] * 4
    assert episodes_per_sim(bag_set) == EXPECTED
    result = run_bag("info", str(tmp_path / "bag"))
    assert result.returncode == 0, result.stderr
    assert EPISODE_LINES in result.stdout
