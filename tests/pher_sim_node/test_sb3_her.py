"""Gymnasium HER learners through RosGoalEnv: compute_reward is the env's own, and Stable-Baselines3's
DDPG + HerReplayBuffer learns FetchReach-v4 on a real sim node over real DDS."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from pher_msgs_py import topics
from pher_sim_node import envs  # noqa: F401 - registers the gymnasium-robotics envs
from pher_sim_node.gym_client import RosGoalEnv
from tests.harness.processes import NodeProcess, wait_for_publishers

pytestmark = [pytest.mark.dds]
SB3_ENV_STEPS = 12_000


def start_sim(spawn: Callable[..., NodeProcess], sim_id: str, seed: int) -> NodeProcess:
    args = [sys.executable, "-m", "pher_sim_node", "--ros-args", "-r", f"__node:=sim_{sim_id}",
            "-p", "env_id:=FetchReach-v4", "-p", f"sim_id:={sim_id}", "-p", f"seed:={seed}"]  # fmt: skip
    return spawn(args, sim_id)


@pytest.mark.timeout(90)
def test_compute_reward_is_the_envs_own_and_vectorized(spawn: Callable[..., NodeProcess], ros_node: Any) -> None:
    """RosGoalEnv.compute_reward is the env's own, vectorized, so SB3's HerReplayBuffer relabels goals through
    the stack as any gymnasium learner may."""
    process = start_sim(spawn, "reward", 0)
    wait_for_publishers(ros_node, [topics.spec_topic("reward")], 30.0, [process])
    remote = RosGoalEnv("reward", context=ros_node.context)
    try:
        local = gym.make("FetchReach-v4").unwrapped
        rng = np.random.default_rng(0)
        achieved = rng.uniform(1.0, 1.5, (1000, 3))
        desired = achieved + rng.normal(0.0, 0.05, (1000, 3))
        infos = np.array([{} for _ in range(1000)])
        rewards = remote.compute_reward(achieved, desired, infos)
        assert rewards.shape == (1000,)
        np.testing.assert_array_equal(rewards, local.compute_reward(achieved, desired, infos))
        assert 0 < (rewards == 0).sum() < 1000  # both outcomes occur, so the threshold is exercised
        observation, _ = remote.reset(seed=3)
        observation, reward, _, _, info = remote.step(remote.action_space.sample())
        same = remote.compute_reward(observation["achieved_goal"], observation["desired_goal"], info)
        assert float(same) == float(reward)  # the reward the sim computed for that transition
    finally:
        remote.close()


def success_rate(model: Any, env: RosGoalEnv, episodes: int, seed: int) -> float:
    successes = []
    for episode in range(episodes):
        observation, _ = env.reset(seed=seed + episode)
        done = False
        while not done:
            action, _ = model.predict(observation, deterministic=True)
            observation, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        successes.append(info["is_success"])
    return float(np.mean(successes))


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_sb3_ddpg_with_her_learns_fetch_reach_through_ros(spawn: Callable[..., NodeProcess], ros_node: Any) -> None:
    """SB3 DDPG + HerReplayBuffer trains through RosGoalEnv (one training sim, one evaluation sim) to
    >= 0.9 deterministic success on FetchReach-v4 within 12,000 env steps (seeded; the time is printed, not
    asserted: a wall-clock budget of 180 s would fail a run that reaches 1.0 at 7,000 env steps in 182 s on a
    CI runner 3× slower than a developer's CPU)."""
    import torch
    from stable_baselines3 import DDPG, HerReplayBuffer
    from stable_baselines3.common.noise import NormalActionNoise

    torch.set_num_threads(1)
    processes = [start_sim(spawn, "sb3_train", 0), start_sim(spawn, "sb3_eval", 1)]
    wait_for_publishers(ros_node, [topics.spec_topic("sb3_train"), topics.spec_topic("sb3_eval")], 30.0, processes)
    train_env = RosGoalEnv("sb3_train", context=ros_node.context)
    eval_env = RosGoalEnv("sb3_eval", context=ros_node.context)
    start = time.perf_counter()
    curve: list[tuple[int, float]] = []
    try:
        model = DDPG(
            "MultiInputPolicy", train_env, replay_buffer_class=HerReplayBuffer,
            replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
            learning_starts=500, batch_size=256, gamma=0.95, learning_rate=1e-3,
            action_noise=NormalActionNoise(np.zeros(4), 0.2 * np.ones(4)),
            policy_kwargs={"net_arch": [64, 64]}, seed=0, verbose=0,
        )  # fmt: skip
        model.learn(5000)
        while model.num_timesteps < SB3_ENV_STEPS:
            curve.append((model.num_timesteps, success_rate(model, eval_env, 10, 1000)))
            if curve[-1][1] >= 0.9:
                break
            model.learn(1000, reset_num_timesteps=False)
    finally:
        train_env.close()
        eval_env.close()
    elapsed = time.perf_counter() - start
    print(f"SB3 DDPG+HER through RosGoalEnv: (env steps, success) {curve}, {elapsed:.0f} s")
    assert curve and curve[-1][1] >= 0.9, f"did not reach 0.9: {curve}"
