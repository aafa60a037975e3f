"""A FetchReach-shaped spec and step records for the policy tests (numpy and the contract only: no torch)."""

from __future__ import annotations

import numpy as np

from pher_msgs_py import EnvSpec, StepRecord


def spec(sim_id: str) -> EnvSpec:
    return EnvSpec(
        sim_id=sim_id, env_id="FetchReach-v4", seed=0, observation_size=10, goal_size=3, action_size=4,
        action_names=("dx", "dy", "dz", "gripper"), action_low=(-1.0,) * 4, action_high=(1.0,) * 4,
        max_episode_steps=50, dt=0.04,
    )  # fmt: skip


def record(episode: int, step: int, seed: int = 0, done: bool = False) -> StepRecord:
    rng = np.random.default_rng([episode, step, seed])
    return StepRecord(
        episode, step, rng.normal(size=10), rng.normal(size=3), rng.normal(size=3),
        np.zeros(4) if step == 0 else rng.uniform(-1, 1, 4), 0.0 if step == 0 else -1.0, False, done, False,
    )  # fmt: skip
