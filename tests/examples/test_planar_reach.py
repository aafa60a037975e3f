"""The example goal env PlanarReach-v0 (examples/planar_reach.py): a proper gymnasium goal env, registered on
import, with a vectorised sparse reward equal to the step reward, seeded resets and Fetch's success semantics."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from examples import planar_reach
from examples.planar_reach import DISTANCE_THRESHOLD, ENV_ID, MAX_EPISODE_STEPS, PlanarReachEnv, fingertip_position


def test_importing_the_module_registers_the_id_with_its_time_limit() -> None:
    env = gym.make(ENV_ID)
    assert isinstance(env.unwrapped, PlanarReachEnv)
    assert env.spec is not None and env.spec.max_episode_steps == MAX_EPISODE_STEPS == 50
    assert env.unwrapped.action_names == ("dx", "dy")  # type: ignore[attr-defined]
    assert gym.make(f"{planar_reach.__name__}:{ENV_ID}").spec.id == ENV_ID  # type: ignore[union-attr]


def test_gymnasiums_env_checker_passes() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the unbounded Box observations warn, as Fetch's do
        check_env(PlanarReachEnv(), skip_render_check=True)


def test_the_spaces_are_those_of_a_goal_env() -> None:
    env = PlanarReachEnv()
    space = env.observation_space
    assert isinstance(space, gym.spaces.Dict) and set(space.spaces) == {"observation", "achieved_goal", "desired_goal"}
    assert space["observation"].shape == (8,) and space["achieved_goal"].shape == space["desired_goal"].shape == (2,)
    assert isinstance(env.action_space, gym.spaces.Box) and env.action_space.shape == (2,)
    assert (env.action_space.low == -1).all() and (env.action_space.high == 1).all()


def test_compute_reward_is_vectorised_and_equals_every_step_reward() -> None:
    env = gym.make(ENV_ID)
    observation, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    achieved, desired, rewards, infos = [], [], [], []
    for _ in range(30):
        observation, reward, _, _, info = env.step(rng.uniform(-1, 1, size=2))
        achieved.append(observation["achieved_goal"])
        desired.append(observation["desired_goal"])
        rewards.append(reward)
        infos.append(info)
    batch = env.unwrapped.compute_reward(np.array(achieved), np.array(desired), infos)  # type: ignore[attr-defined]
    assert batch.shape == (30,)
    np.testing.assert_array_equal(batch, rewards)
    # HER's use: one achieved goal against a batch of relabelled goals
    goals = rng.uniform(-0.2, 0.2, size=(4, 2))
    relabelled = env.unwrapped.compute_reward(np.repeat(achieved[:1], 4, axis=0), goals, None)  # type: ignore[attr-defined]
    assert relabelled.shape == (4,) and set(relabelled.tolist()) <= {-1.0, 0.0}


def test_the_reward_is_zero_and_success_one_exactly_within_the_threshold() -> None:
    env = PlanarReachEnv()
    env.reset(seed=1)
    tip = env._achieved_goal()
    inside, outside = tip + [0.99 * DISTANCE_THRESHOLD, 0.0], tip + [1.01 * DISTANCE_THRESHOLD, 0.0]
    assert env.compute_reward(tip, inside, {}) == 0.0 and env.compute_reward(tip, outside, {}) == -1.0
    env.goal = inside
    _, reward, terminated, truncated, info = env.step(np.zeros(2))
    assert info["is_success"] == (1.0 if reward == 0.0 else 0.0)
    assert not terminated and not truncated


def test_a_fingertip_driven_onto_the_goal_succeeds() -> None:
    """Actions along the goal direction reach every goal of 10 seeded episodes: the goals are reachable."""
    env = gym.make(ENV_ID)
    for seed in range(10):
        observation, info = env.reset(seed=seed)
        assert info["is_success"] == 0.0  # goals start at least MIN_GOAL_DISTANCE away
        for _ in range(MAX_EPISODE_STEPS):
            error = observation["desired_goal"] - observation["achieved_goal"]
            observation, reward, _, truncated, info = env.step(np.clip(error / planar_reach.ACTION_SCALE, -1, 1))
        assert truncated and info["is_success"] == 1.0 and reward == 0.0


def test_reset_with_a_seed_is_deterministic() -> None:
    first, second = gym.make(ENV_ID), gym.make(ENV_ID)
    a, _ = first.reset(seed=5)
    b, _ = second.reset(seed=5)
    c, _ = second.reset(seed=6)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    assert not np.array_equal(a["desired_goal"], c["desired_goal"])
    actions = np.random.default_rng(1).uniform(-1, 1, size=(10, 2))
    second.reset(seed=5)
    for action in actions:
        step_a, step_b = first.step(action), second.step(action)
        for key in step_a[0]:
            np.testing.assert_array_equal(step_a[0][key], step_b[0][key])


@pytest.mark.parametrize("angles", [(0.0, 0.0), (np.pi / 2, 0.0), (0.3, -1.2)])
def test_the_achieved_goal_is_the_forward_kinematics_of_the_joints(angles: tuple[float, float]) -> None:
    env = PlanarReachEnv()
    env.reset(seed=0)
    env.data.qpos[:] = angles
    import mujoco

    mujoco.mj_forward(env.model, env.data)
    np.testing.assert_allclose(env._achieved_goal(), fingertip_position(np.array(angles)), atol=1e-12)
