"""A small stand-in for the stack, for the tool tests: publishes real records over real DDS.

Per sim: the latched spec and goal, step records of ``--episodes`` episodes of ``--steps`` steps, the
joint command answering each step, joint states (alternately with empty ``effort`` and empty ``velocity``:
Fast CDR shapes rosbags cannot read, see pher_msgs_py/bag/cdr.py) and one learner stats message per episode. Content is
deterministic in ``--seed``. ``--faults`` adds, on the first sim, a gap (episode 1 loses step 2, so the
learner drops it out of order) and an identical republish (episode 2, step 3, ignored by assembly).

It waits until every topic it publishes has ``--wait-subscribers`` subscriptions, publishes at
``--rate`` step records per second (all sims each tick), waits for all acknowledgements, prints one line
``SENT {json per-topic counts}`` and, with ``--forever``, keeps publishing step records and joint states at ``--rate``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from pher_msgs_py import EnvSpec, JointCommand, LearnerStats, StepRecord
from pher_msgs_py.qos_profiles import COMMAND_QOS, LATCHED_QOS, SENSOR_QOS, STATS_QOS, STEP_QOS
from pher_msgs_py.ros_env import ensure_ros_isolation
from pher_msgs_py.ros_messages import to_msg
from pher_msgs_py.topics import (
    LEARNER_STATS_TOPIC,
    command_topic,
    goal_topic,
    joint_states_topic,
    spec_topic,
    step_topic,
)
from tests.harness.waiting import poll

OBSERVATION, GOAL, ACTION = 10, 3, 4


def episode_records(rng: np.random.Generator, episode: int, steps: int) -> list[StepRecord]:
    desired = rng.normal(size=GOAL)
    records = []
    for k in range(steps + 1):
        records.append(
            StepRecord(
                episode=episode,
                step=k,
                observation=rng.normal(size=OBSERVATION),
                achieved_goal=rng.normal(size=GOAL),
                desired_goal=desired,
                action=np.zeros(ACTION) if k == 0 else rng.uniform(-1, 1, size=ACTION),
                reward=0.0 if k == 0 else float(-rng.integers(0, 2)),
                terminated=False,
                truncated=k == steps,
                is_success=bool(k > 0 and rng.integers(0, 2)),
            )
        )
    return records


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sims", default="sim_a")
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--steps", type=int, default=5)
    parser.add_argument("--rate", type=float, default=200.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--wait-subscribers", type=int, default=0, help="subscriptions each step topic needs")
    parser.add_argument("--wait-others", type=int, default=None, help="subscriptions the other topics need")
    parser.add_argument("--faults", action="store_true")
    parser.add_argument("--forever", action="store_true")
    args = parser.parse_args()
    ensure_ros_isolation()
    sims = args.sims.split(",")
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node("stack_publisher", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    pubs: dict[str, object] = {}
    for sim in sims:
        pubs[spec_topic(sim)] = node.create_publisher(String, spec_topic(sim), LATCHED_QOS)
        pubs[goal_topic(sim)] = node.create_publisher(PoseStamped, goal_topic(sim), LATCHED_QOS)
        pubs[step_topic(sim)] = node.create_publisher(Float64MultiArray, step_topic(sim), STEP_QOS)
        pubs[command_topic(sim)] = node.create_publisher(Float64MultiArray, command_topic(sim), COMMAND_QOS)
        pubs[joint_states_topic(sim)] = node.create_publisher(JointState, joint_states_topic(sim), SENSOR_QOS)
    pubs[LEARNER_STATS_TOPIC] = node.create_publisher(Float64MultiArray, LEARNER_STATS_TOPIC, STATS_QOS)
    sent = dict.fromkeys(pubs, 0)

    def publish(topic: str, message: object) -> None:
        pubs[topic].publish(message)  # type: ignore[attr-defined]
        sent[topic] += 1

    others = args.wait_subscribers if args.wait_others is None else args.wait_others
    needed = {t: args.wait_subscribers if t.endswith("/step") else others for t in pubs}
    subscribed = lambda: all(node.count_subscribers(t) >= n for t, n in needed.items())  # noqa: E731
    if args.wait_subscribers and not poll(subscribed, 15.0, lambda: executor.spin_once(timeout_sec=0.05)):
        missing = {t: node.count_subscribers(t) for t in pubs}
        print(f"timed out waiting for subscribers: {missing}", file=sys.stderr)
        return 3
    time.sleep(0.3)
    rng = np.random.default_rng(args.seed)
    for sim in sims:
        spec = EnvSpec(
            sim_id=sim,
            env_id="Fake-v0",
            seed=args.seed,
            observation_size=OBSERVATION,
            goal_size=GOAL,
            action_size=ACTION,
            action_names=("dx", "dy", "dz", "grip"),
            action_low=(-1.0,) * ACTION,
            action_high=(1.0,) * ACTION,
            max_episode_steps=args.steps,
            dt=0.04,
            joint_names=("j1", "j2"),
        )
        publish(spec_topic(sim), to_msg(spec))
    period = 1.0 / args.rate
    next_tick = time.monotonic()
    for episode in range(args.episodes):
        per_sim = {sim: episode_records(rng, episode, args.steps) for sim in sims}
        for sim in sims:
            goal = PoseStamped()
            goal.header.frame_id = "world"
            goal.pose.position.x, goal.pose.position.y, goal.pose.position.z = per_sim[sim][0].desired_goal.tolist()
            publish(goal_topic(sim), goal)
        for k in range(args.steps + 1):
            for index, sim in enumerate(sims):
                record = per_sim[sim][k]
                faulty = args.faults and index == 0
                if not (faulty and episode == 1 and k == 2):
                    publish(step_topic(sim), to_msg(record))
                if faulty and episode == 2 and k == 3:
                    publish(step_topic(sim), to_msg(record))
                if k < args.steps:
                    publish(command_topic(sim), to_msg(JointCommand(episode, k, rng.uniform(-1, 1, size=ACTION))))
                state = JointState()
                state.header.stamp = node.get_clock().now().to_msg()
                state.name = ["j1", "j2"]
                state.position = record.observation[:2].tolist()
                # alternate the two Fast CDR shapes rosbags cannot read: empty effort, empty velocity
                if k % 2:
                    state.effort = record.observation[2:4].tolist()
                else:
                    state.velocity = record.observation[2:4].tolist()
                publish(joint_states_topic(sim), state)
            next_tick += period
            time.sleep(max(0.0, next_tick - time.monotonic()))
        stats = LearnerStats(episodes_stored=episode + 1, env_steps=(episode + 1) * args.steps, test_success=math.nan)
        publish(LEARNER_STATS_TOPIC, to_msg(stats))
    for publisher in pubs.values():
        publisher.wait_for_all_acked(Duration(seconds=5.0))  # type: ignore[attr-defined]
    print("SENT " + json.dumps(sent), flush=True)
    episode = args.episodes
    while args.forever:
        for sim in sims:
            publish(step_topic(sim), to_msg(episode_records(rng, episode, 1)[0]))
            publish(joint_states_topic(sim), JointState(name=["j1", "j2"], position=[0.0, 1.0]))
        next_tick += period
        time.sleep(max(0.0, next_tick - time.monotonic()))
    time.sleep(0.5)
    node.destroy_node()
    context.try_shutdown()
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:  # stopped by the test harness (SIGINT)
        sys.exit(0)
