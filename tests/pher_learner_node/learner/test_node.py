"""The learner node as a real process over DDS; the test plays a training sim, an eval sim and the policy.

Records are real FetchReach-v4 steps made in the test process. Checks: complete episodes are stored
and trained on (updates at the configured ratio, versioned weights), a cut and a duplicated episode
are dropped and counted, the epoch's evaluation request goes out and its episodes give test success
and a CSV row, SIGINT writes a checkpoint with exit 0, and a resumed learner continues from it.
"""

from __future__ import annotations

import csv
import math
import signal
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from std_msgs.msg import Float64MultiArray, String, UInt8MultiArray

from pher_learner_node.training.rollout import make_env
from pher_msgs_py import EnvSpec, LearnerStats, StepRecord, WeightsPayload
from pher_msgs_py.qos_profiles import LATCHED_QOS, STATS_QOS, STEP_QOS
from pher_msgs_py.ros_messages import to_msg
from pher_msgs_py.topics import LEARNER_STATS_TOPIC, POLICY_WEIGHTS_TOPIC, spec_topic, step_topic
from tests.harness.waiting import spin_once, spin_until

pytestmark = pytest.mark.dds
TRAIN, EVAL = "reach_0", "reach_eval"
PARAMS = ["network.hidden_size:=16", "network.hidden_layers:=2", "ddpg.batch_size:=32", "train.env_id:=FetchReach-v4",
          "train.cycles_per_epoch:=1", "train.episodes_per_cycle:=2", "train.num_envs:=1", "train.updates_per_cycle:=4",
          "train.epochs:=3", "train.test_episodes:=2", "train.torch_threads:=1", "replay.capacity_transitions:=5000",
          "stats_period_s:=0.2", "checkpoint_period_s:=0.0"]  # fmt: skip
SIM_STEP_S = 0.005
"""The pace of the records the test publishes at most (a lockstep FetchReach sim's steps come every ~2.5 ms)."""


def make_spec(sim_id: str, env) -> EnvSpec:
    return EnvSpec(sim_id=sim_id, env_id="FetchReach-v4", seed=0, observation_size=10, goal_size=3, action_size=4,
                   action_names=("dx", "dy", "dz", "gripper"), action_low=(-1.0,) * 4, action_high=(1.0,) * 4,
                   max_episode_steps=50, dt=float(env.unwrapped.dt))  # fmt: skip


def episode_records(env, episode: int, rng: np.random.Generator, success_bias: bool = False) -> list[StepRecord]:
    observation, _ = env.reset(seed=int(rng.integers(1 << 30)))
    records = [StepRecord(episode, 0, observation["observation"], observation["achieved_goal"],
                          observation["desired_goal"], np.zeros(4), 0.0, False, False, False)]  # fmt: skip
    for step in range(1, 51):
        action = rng.uniform(-1, 1, 4)
        observation, reward, terminated, truncated, info = env.step(action)
        records.append(StepRecord(episode, step, observation["observation"], observation["achieved_goal"],
                                  observation["desired_goal"], action, float(reward), bool(terminated),
                                  bool(truncated), bool(info["is_success"])))  # fmt: skip
    return records


def test_learner_stores_drops_trains_evaluates_checkpoints_and_resumes(ros_node, spawn, tmp_path: Path) -> None:
    node = ros_node
    env = make_env("FetchReach-v4")
    rng = np.random.default_rng(0)
    spec_publishers = {sim: node.create_publisher(String, spec_topic(sim), LATCHED_QOS) for sim in (TRAIN, EVAL)}
    for sim, publisher in spec_publishers.items():
        publisher.publish(to_msg(make_spec(sim, env)))
    steps = {sim: node.create_publisher(Float64MultiArray, step_topic(sim), STEP_QOS) for sim in (TRAIN, EVAL)}
    stats: list[LearnerStats] = []
    weights: list[WeightsPayload] = []
    node.create_subscription(
        Float64MultiArray, LEARNER_STATS_TOPIC, lambda m: stats.append(LearnerStats.from_msg(m)), STATS_QOS
    )
    node.create_subscription(
        UInt8MultiArray, POLICY_WEIGHTS_TOPIC, lambda m: weights.append(WeightsPayload.from_msg(m)), LATCHED_QOS
    )
    argv = [sys.executable, "-m", "pher_learner_node.learner.node", "--ros-args", "-p", f"sim_ids:=[{TRAIN}]",
            "-p", f"eval_sim_ids:=[{EVAL}]", "-p", f"out_dir:={tmp_path}"]  # fmt: skip
    for param in PARAMS:
        argv += ["-p", param]
    learner = spawn(argv, "learner")
    assert spin_until(node, lambda: bool(stats), 40.0), learner.log()
    assert spin_until(node, lambda: node.get_subscriptions_info_by_topic(step_topic(EVAL)) != [], 10.0)

    def send(sim: str, records: list[StepRecord]) -> None:
        for record in records:
            steps[sim].publish(to_msg(record))
            spin_once(node, SIM_STEP_S)

    first = episode_records(env, 0, rng)
    # a lockstep sim republishes step 0 while it waits: a republish of step 0 must not drop the open
    # episode as incomplete
    send(TRAIN, [first[0], first[0], first[0], *first[1:]])
    send(TRAIN, episode_records(env, 1, rng)[:20])  # cut short: the sim "crashed"
    send(TRAIN, episode_records(env, 2, rng))
    assert spin_until(node, lambda: stats[-1].episodes_stored == 2 and stats[-1].updates == 4, 30.0), learner.log()
    assert stats[-1].dropped_incomplete == 1 and stats[-1].transitions_stored == 100 and stats[-1].env_steps == 100
    # epoch 1 (2 episodes, 2 updates each) ended: its snapshot was published with an evaluation request
    assert spin_until(node, lambda: any(w.metadata["eval_round"] > 0 for w in weights), 10.0)
    assert [w.version for w in weights] == sorted(w.version for w in weights)
    send(TRAIN, episode_records(env, 0, rng))  # an episode id this sim already completed: duplicate
    assert spin_until(node, lambda: stats[-1].dropped_duplicate == 1, 10.0)
    for episode in range(2):
        send(EVAL, episode_records(env, episode, rng))
    assert spin_until(node, lambda: stats[-1].epoch == 1 and stats[-1].test_episodes == 2, 20.0), learner.log()
    assert stats[-1].test_success in (0.0, 0.5, 1.0) and stats[-1].buffer_fill == pytest.approx(100 / 5000)
    assert not math.isnan(stats[-1].mean_abs_td)
    rows = list(csv.DictReader(Path(tmp_path / "progress.csv").read_text().splitlines()))
    assert [(r["epoch"], r["env_steps"], r["updates"], r["test_episodes"]) for r in rows] == [("1", "100", "4", "2")]

    learner.send(signal.SIGINT)
    assert learner.wait(timeout=30.0) == 0, learner.log()
    assert (tmp_path / "checkpoint.pt").is_file()

    weights.clear()
    stats.clear()
    resumed = spawn([*argv, "-p", "resume:=true"], "learner_resumed")
    assert spin_until(node, lambda: bool(stats) and bool(weights), 40.0), resumed.log()
    assert (stats[-1].episodes_stored, stats[-1].updates, stats[-1].epoch) == (2, 4, 1)
    send(TRAIN, episode_records(env, 10, rng))
    send(TRAIN, episode_records(env, 11, rng))
    assert spin_until(node, lambda: stats[-1].updates == 8 and stats[-1].episodes_stored == 4, 30.0), resumed.log()
    dropped = stats[-1].dropped_incomplete

    def reannounce(spec: EnvSpec) -> None:
        """Publish the sim's new spec and wait until the learner has taken it (its log says so)."""
        announced = resumed.log().count(f"{TRAIN} re-announced its spec")
        spec_publishers[TRAIN].publish(to_msg(spec))
        spin_until(
            node, lambda: resumed.log().count(f"{TRAIN} re-announced its spec") > announced, 20.0,
            f"the learner takes {TRAIN}'s new spec (seed {spec.seed})", processes=[resumed],
        )  # fmt: skip

    # a re-seed (RosGoalEnv.reset(seed=...) makes the sim re-announce its spec with the new seed, after the
    # new episode's first records) is not taken for a respawn and keeps the open episode
    reseeded = list(episode_records(env, 12, rng))
    send(TRAIN, reseeded[:5])
    reannounce(replace(make_spec(TRAIN, env), seed=7))
    send(TRAIN, reseeded[5:])
    assert spin_until(node, lambda: stats[-1].episodes_stored == 5, 20.0), resumed.log()
    assert stats[-1].dropped_incomplete == dropped
    # a respawn: the crash cut episode 13; the new process (new spec) numbers from 0 again
    send(TRAIN, episode_records(env, 13, rng)[:5])
    reannounce(replace(make_spec(TRAIN, env), seed=8))
    send(TRAIN, episode_records(env, 0, rng))
    assert spin_until(node, lambda: stats[-1].episodes_stored == 6, 20.0), resumed.log()
    assert stats[-1].dropped_incomplete == dropped + 1  # the cut episode 13; episode id 0 is no duplicate
    assert resumed.stop(signal.SIGTERM, timeout=30.0) == 0, resumed.log()


def test_a_sim_of_another_env_or_sizes_is_ignored_and_the_right_one_trains(ros_node, spawn, tmp_path: Path) -> None:
    """The learner's configured env (``train.env_id``) chooses the sims, not the first spec heard: a FetchPush
    sim heard first by a learner configured for FetchReach, and a spec whose sizes differ from the local env's,
    are each ignored with an error line, and a matching sim heard after them trains. (Training on the first
    sim would refuse the FetchReach sims and record FetchReach-v4 for a FetchPush actor, so ``pher-export``
    would write a wrong sidecar.)"""
    node = ros_node
    env = make_env("FetchReach-v4")
    push = replace(make_spec("push_0", env), env_id="FetchPush-v4", observation_size=25)
    wrong_sizes = replace(make_spec("reach_bad", env), observation_size=11)
    good = make_spec(TRAIN, env)
    publishers = {spec.sim_id: node.create_publisher(String, spec_topic(spec.sim_id), LATCHED_QOS)
                  for spec in (push, wrong_sizes, good)}  # fmt: skip
    stats: list[LearnerStats] = []
    node.create_subscription(
        Float64MultiArray, LEARNER_STATS_TOPIC, lambda m: stats.append(LearnerStats.from_msg(m)), STATS_QOS
    )
    publishers["push_0"].publish(to_msg(push))
    publishers["reach_bad"].publish(to_msg(wrong_sizes))
    argv = [sys.executable, "-m", "pher_learner_node.learner.node", "--ros-args",
            "-p", f"sim_ids:=[push_0, reach_bad, {TRAIN}]", "-p", f"out_dir:={tmp_path}"]  # fmt: skip
    for param in PARAMS:
        argv += ["-p", param]
    learner = spawn(argv, "learner")

    def logged() -> bool:
        log = learner.log()
        return ("ignoring push_0: it runs FetchPush-v4, this learner trains FetchReach-v4 (train.env_id)" in log
                and "ignoring reach_bad: its spec sizes" in log)  # fmt: skip

    assert spin_until(node, logged, 40.0), learner.log()
    assert learner.returncode is None and not stats, learner.log()  # alive, and not training (no stats yet)
    publishers[TRAIN].publish(to_msg(good))
    assert spin_until(node, lambda: node.get_subscriptions_info_by_topic(step_topic(TRAIN)) != [], 20.0)
    assert node.get_subscriptions_info_by_topic(step_topic("push_0")) == []
    assert node.get_subscriptions_info_by_topic(step_topic("reach_bad")) == []
    publisher = node.create_publisher(Float64MultiArray, step_topic(TRAIN), STEP_QOS)
    for record in episode_records(env, 0, np.random.default_rng(1)):
        publisher.publish(to_msg(record))
        spin_once(node, SIM_STEP_S)
    assert spin_until(node, lambda: stats[-1].episodes_stored == 1, 20.0), learner.log()
    assert learner.stop(signal.SIGTERM, timeout=30.0) == 0, learner.log()
