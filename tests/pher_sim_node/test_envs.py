"""Every supported env id builds a core whose spec matches the gymnasium env (DDS-free)."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from pher_msgs_py import EnvSpec, SegmentSizes
from pher_sim_node import env_catalog, envs
from pher_sim_node.config import SimConfig
from pher_sim_node.core import SimCore

REQUIRED = [
    "FetchReach-v4",
    "FetchPush-v4",
    "FetchPickAndPlace-v4",
    "FetchSlide-v4",
    "HandManipulateBlock-v1",
    "HandManipulateBlockRotateZ-v1",
    "HandManipulateBlockRotateXYZ-v1",
    "HandManipulateBlockRotateParallel-v1",
    "HandManipulateBlockFull-v1",
    "HandManipulateBlock_BooleanTouchSensors-v1",
    "HandManipulateBlockRotateXYZ_ContinuousTouchSensors-v1",
]


def test_required_ids_are_supported() -> None:
    supported = envs.supported_env_ids()
    assert set(REQUIRED) <= set(supported)
    assert not [
        env_id
        for env_id in supported
        if not env_catalog.FETCH_PATTERN.match(env_id) and "HandManipulateBlock" not in env_id
    ]


@pytest.mark.parametrize("env_id", envs.supported_env_ids())
def test_spec_matches_the_gymnasium_env(env_id: str) -> None:
    core = SimCore(SimConfig(env_id, seed=3))
    reference = gym.make(env_id)
    spec = core.spec
    assert EnvSpec.from_json(spec.to_json()) == spec
    assert spec.observation_size == reference.observation_space["observation"].shape[0]
    assert spec.goal_size == reference.observation_space["desired_goal"].shape[0]
    assert spec.action_size == reference.action_space.shape[0]
    assert spec.action_low == tuple(float(v) for v in reference.action_space.low)
    assert spec.max_episode_steps == reference.spec.max_episode_steps
    assert spec.dt == reference.unwrapped.dt
    model = reference.unwrapped.model
    if env_id.startswith("Fetch"):
        assert spec.action_names == ("dx", "dy", "dz", "gripper")
    else:
        assert spec.action_names == tuple(
            mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, i) for i in range(model.nu)
        )
    joint_names = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(model.njnt)}
    assert spec.joint_names and set(spec.joint_names) <= joint_names
    assert all(name.startswith("robot0:") for name in spec.joint_names)
    names, position, velocity, effort = core.joint_state()
    assert len(names) == position.size == velocity.size == effort.size
    expected, _ = reference.reset(seed=3)
    assert core.current.observation.tobytes() == expected["observation"].tobytes()
    position, quaternion = core.goal_pose()
    assert position.tobytes() == expected["desired_goal"][:3].tobytes()
    assert np.isclose(np.linalg.norm(quaternion), 1.0)
    core.close()


def test_robot_joint_counts() -> None:
    fetch = SimCore(SimConfig("FetchPush-v4"))
    hand = SimCore(SimConfig("HandManipulateBlock-v1"))
    assert len(fetch.spec.joint_names) == 15 and "robot0:shoulder_pan_joint" in fetch.spec.joint_names
    assert len(hand.spec.joint_names) == 24 and "object:joint" not in hand.spec.joint_names


@pytest.mark.parametrize(
    ("env_id", "sim_id"),
    [
        ("FetchPush-v4", "fetch_push_0"),
        ("FetchPickAndPlace-v4", "fetch_pick_and_place_0"),
        ("HandManipulateBlockRotateXYZ-v1", "hand_manipulate_block_rotate_xyz_0"),
        ("HandManipulateBlock_BooleanTouchSensors-v1", "hand_manipulate_block_boolean_touch_sensors_0"),
    ],
)
def test_default_sim_id(env_id: str, sim_id: str) -> None:
    assert envs.default_sim_id(env_id) == sim_id


@pytest.mark.parametrize("env_id", ["fetchpush-v4", "NoSuchEnv-v0"])
def test_unregistered_ids_list_the_supported_ones(env_id: str) -> None:
    with pytest.raises(envs.UnsupportedEnvError, match=r"supported ids: .*FetchReach-v4.*HandManipulateBlock-v1"):
        envs.check_env_id(env_id)


@pytest.mark.parametrize(("env_id", "why"), [("CartPole-v1", "observation space is Box, not a Dict"),
                                             ("FetchPush-v1", "gym.make failed: DependencyNotInstalled"),
                                             ("", "is empty")])  # fmt: skip
def test_other_envs_name_the_rule_they_break(env_id: str, why: str) -> None:
    with pytest.raises(envs.UnsupportedEnvError, match=why):
        envs.check_env_id(env_id)


@pytest.mark.parametrize(("env_id", "sizes"), [("FetchReach-v4", (10, 3, 4)), ("HandManipulateBlock-v1", (61, 7, 20))])
def test_segment_sizes_are_the_spaces(env_id: str, sizes: tuple[int, int, int]) -> None:
    env = envs.make_env(env_id)
    try:
        assert envs.segment_sizes(env) == SegmentSizes(*sizes)
    finally:
        env.close()
