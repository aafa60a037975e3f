"""``train_local --from-bag``: real FetchReach episodes → a real rosbag2 bag → the trainer's replay buffer."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import gymnasium_robotics
import numpy as np
from rclpy.serialization import serialize_message

from pher_learner_node.checkpoint import load_checkpoint
from pher_learner_node.config import LearnerConfig
from pher_learner_node.learner.episode_assembly import episode_from_records
from pher_learner_node.params import unflatten
from pher_learner_node.training.train_local import LocalTrainer, main
from pher_msgs_py import EnvSpec, StepRecord
from pher_msgs_py.bag import BagRecorderCore
from pher_msgs_py.bag.recorder import STEP_TYPE
from pher_msgs_py.ros_messages import to_msg
from pher_msgs_py.topics import spec_topic, step_topic

gym.register_envs(gymnasium_robotics)
ENV = "FetchReach-v4"


def rollout_records(seed: int, episodes: int) -> list[list[StepRecord]]:
    """Real MuJoCo episodes with random actions, as the sim node would publish them."""
    env = gym.make(ENV)
    rng = np.random.default_rng(seed)
    result = []
    for number in range(episodes):
        observation, info = env.reset(seed=seed if number == 0 else None)
        records = [
            StepRecord(number, 0, observation["observation"], observation["achieved_goal"], observation["desired_goal"],
                       np.zeros(4), 0.0, False, False, bool(info.get("is_success", 0.0)))
        ]  # fmt: skip
        for step in range(1, env.spec.max_episode_steps + 1):  # type: ignore[union-attr]
            action = rng.uniform(-1, 1, 4)
            observation, reward, terminated, truncated, info = env.step(action)
            records.append(
                StepRecord(number, step, observation["observation"], observation["achieved_goal"],
                           observation["desired_goal"], action, float(reward), bool(terminated), bool(truncated),
                           bool(info["is_success"]))
            )  # fmt: skip
        result.append(records)
    env.close()
    return result


def record_bag(directory: Path, sim_id: str, episodes: list[list[StepRecord]]) -> None:
    spec = EnvSpec(sim_id, ENV, 0, 10, 3, 4, ("dx", "dy", "dz", "gripper"), (-1.0,) * 4, (1.0,) * 4, 50, 0.04)
    recorder = BagRecorderCore(directory)
    t_ns = 1_000
    recorder.write(spec_topic(sim_id), "std_msgs/msg/String", serialize_message(to_msg(spec)), t_ns)
    for records in episodes:
        for record in records:
            t_ns += 1_000
            recorder.write(step_topic(sim_id), STEP_TYPE, serialize_message(to_msg(record)), t_ns)
    recorder.close()


def small_config(tmp_path: Path) -> LearnerConfig:
    return unflatten(
        LearnerConfig,
        {"train.env_id": ENV, "train.num_envs": 1, "train.test_episodes": 2, "ddpg.batch_size": 32,
         "network.hidden_size": 16, "replay.capacity_transitions": 10_000, "replay.mode": "pher"},
    )  # fmt: skip


def test_bag_episodes_land_in_the_replay_buffer_exactly(tmp_path: Path) -> None:
    episodes = rollout_records(seed=5, episodes=3)
    record_bag(tmp_path / "bag", "fetch_reach_0", episodes)
    record_bag(tmp_path / "eval_bag", "fetch_reach_eval", rollout_records(seed=6, episodes=1))
    trainer = LocalTrainer(small_config(tmp_path), tmp_path / "run")
    try:
        assert trainer.ingest_bags([tmp_path / "bag", tmp_path / "eval_bag"]) == 3  # the eval sim's episode is left out
        buffer = trainer.core.replay.buffer
        assert buffer.size == 3
        for slot, records in enumerate(episodes):
            expected = episode_from_records(records)
            np.testing.assert_array_equal(
                buffer.observation[slot], expected.observation.astype(buffer.observation.dtype)
            )
            np.testing.assert_array_equal(buffer.action[slot], expected.action.astype(buffer.action.dtype))
        assert trainer.env_steps == 150
    finally:
        trainer.close()


def test_cli_trains_offline_from_a_bag_and_checkpoints(tmp_path: Path) -> None:
    record_bag(tmp_path / "bag", "fetch_reach_0", rollout_records(seed=1, episodes=2))
    out = tmp_path / "run"
    rc = main(["--out", str(out), "--env", ENV, "--num-envs", "1", "--test-episodes", "2", "--batch-size", "32",
               "--network.hidden_size", "16", "--replay.capacity_transitions", "10000",
               "--from-bag", str(tmp_path / "bag"), "--offline-updates", "25", "--no-progress", "--no-plot"])  # fmt: skip
    assert rc == 0
    state = load_checkpoint(out / "checkpoint.pt")
    assert state["core"]["updates"] == 25
    assert state["core"]["episodes"] == 2
    assert (out / "progress.csv").read_text().count("\n") == 2


def test_cli_rejects_a_bag_of_another_env_and_a_missing_bag(tmp_path: Path) -> None:
    records = rollout_records(seed=2, episodes=1)
    spec = EnvSpec("push_0", "FetchPush-v4", 0, 10, 3, 4, ("a", "b", "c", "d"), (-1.0,) * 4, (1.0,) * 4, 50, 0.04)
    recorder = BagRecorderCore(tmp_path / "bag")
    recorder.write(spec_topic("push_0"), "std_msgs/msg/String", serialize_message(to_msg(spec)), 1)
    for i, record in enumerate(records[0]):
        recorder.write(step_topic("push_0"), STEP_TYPE, serialize_message(to_msg(record)), 2 + i)
    recorder.close()
    common = ["--env", ENV, "--num-envs", "1", "--test-episodes", "1", "--no-progress", "--no-plot",
              "--replay.capacity_transitions", "10000"]  # fmt: skip
    assert (
        main(["--out", str(tmp_path / "a"), *common, "--from-bag", str(tmp_path / "bag"), "--offline-updates", "1"])
        == 2
    )
    assert (
        main(["--out", str(tmp_path / "b"), *common, "--from-bag", str(tmp_path / "nope"), "--offline-updates", "1"])
        == 2
    )
    assert main(["--out", str(tmp_path / "c"), *common, "--offline-updates", "1"]) == 2
