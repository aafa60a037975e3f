"""The catalog of goal environments this node serves, and how each maps onto the contract.

Supported ids (gymnasium-robotics 1.4.2 with mujoco 3.11):

- Fetch: ``FetchReach-v4``, ``FetchPush-v4``, ``FetchPickAndPlace-v4``, ``FetchSlide-v4`` and their ``Dense``
  reward variants. Action names ``dx, dy, dz, gripper`` (Cartesian gripper displacement and finger command).
- ShadowHand block: ``HandManipulateBlock-v1`` and every variant of that family (``RotateZ``, ``RotateXYZ``,
  ``RotateParallel``, ``Full``, ``_BooleanTouchSensors``, ``_ContinuousTouchSensors``, ``Dense``).
  Action names are the MuJoCo actuator names (20 position targets).

Joint names are the robot's real MuJoCo joint names: every hinge or slide joint whose name starts with
``robot0:`` (the object's and the target's free joints are not part of the robot).
"""

from __future__ import annotations

import contextlib
import io
import re
from dataclasses import dataclass
from enum import Enum
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
import numpy.typing as npt

from pher_msgs_py.step import SegmentSizes

# gymnasium_robotics prints a notice about the Adroit envs (not served here) on import; keep stderr for errors.
with contextlib.redirect_stderr(io.StringIO()):
    import gymnasium_robotics

gym.register_envs(gymnasium_robotics)

FETCH_PATTERN = re.compile(r"^Fetch(Reach|Push|PickAndPlace|Slide)(Dense)?-v4$")
HAND_PATTERN = re.compile(
    r"^HandManipulateBlock(RotateZ|RotateXYZ|RotateParallel|Full)?"
    r"(_BooleanTouchSensors|_ContinuousTouchSensors)?(Dense)?-v1$"
)
ROBOT_JOINT_PREFIX = "robot0:"
FETCH_ACTION_NAMES = ("dx", "dy", "dz", "gripper")


class UnsupportedEnvError(ValueError):
    """The env id is not one of the goal environments this node serves."""

    def __init__(self, env_id: str) -> None:
        self.env_id = env_id
        super().__init__(
            f"env_id {env_id!r} is not a supported goal environment; supported ids: {', '.join(supported_env_ids())}"
        )


class Family(Enum):
    """Which robot an env id drives."""

    FETCH = "fetch"
    HAND = "hand"


def supported_env_ids() -> list[str]:
    """Every registered id this node accepts, sorted."""
    return sorted(env_id for env_id in gym.registry if family_of(env_id) is not None)


def family_of(env_id: str) -> Family | None:
    if FETCH_PATTERN.match(env_id):
        return Family.FETCH
    if HAND_PATTERN.match(env_id):
        return Family.HAND
    return None


def check_env_id(env_id: str) -> Family:
    """Return the family of ``env_id`` or raise :class:`UnsupportedEnvError` (listing the supported ids)."""
    family = family_of(env_id)
    if family is None or env_id not in gym.registry:
        raise UnsupportedEnvError(env_id)
    return family


@dataclass(frozen=True)
class RobotJoints:
    """Index maps from the robot's joints into MuJoCo's ``qpos``, ``qvel`` and ``qfrc_actuator``."""

    names: tuple[str, ...]
    qpos_index: npt.NDArray[np.intp]
    dof_index: npt.NDArray[np.intp]


def robot_joints(model: Any) -> RobotJoints:
    """The robot's hinge and slide joints (one qpos and one dof each), in model order."""
    names: list[str] = []
    qpos: list[int] = []
    dofs: list[int] = []
    one_dof = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    for joint in range(int(model.njnt)):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, joint) or ""
        if name.startswith(ROBOT_JOINT_PREFIX) and int(model.jnt_type[joint]) in one_dof:
            names.append(name)
            qpos.append(int(model.jnt_qposadr[joint]))
            dofs.append(int(model.jnt_dofadr[joint]))
    return RobotJoints(tuple(names), np.asarray(qpos, dtype=np.intp), np.asarray(dofs, dtype=np.intp))


def action_names(family: Family, model: Any, action_size: int) -> tuple[str, ...]:
    """Fetch: ``dx, dy, dz, gripper``; Hand: the actuator names of the MuJoCo model."""
    names: tuple[str, ...]
    if family is Family.FETCH:
        names = FETCH_ACTION_NAMES
    else:
        names = tuple(
            mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, i) or f"actuator_{i}" for i in range(int(model.nu))
        )
    if len(names) != action_size:
        raise ValueError(f"{family.value}: {len(names)} action names for an action of size {action_size}")
    return names


def make_env(env_id: str, max_episode_steps: int = 0, render_size: tuple[int, int] | None = None) -> gym.Env[Any, Any]:
    """``gym.make`` exactly as a local replay would (same wrappers), after checking the id.

    ``max_episode_steps`` 0 keeps the registered limit. ``render_size`` ``(width, height)`` enables offscreen
    ``rgb_array`` rendering (which does not touch the physics state, so it does not affect determinism).
    """
    check_env_id(env_id)
    kwargs: dict[str, Any] = {}
    if max_episode_steps > 0:
        kwargs["max_episode_steps"] = max_episode_steps
    if render_size is not None:
        kwargs.update(render_mode="rgb_array", width=render_size[0], height=render_size[1])
    env = gym.make(env_id, **kwargs)
    space = env.observation_space
    if not isinstance(space, gym.spaces.Dict) or set(space.spaces) != {"observation", "achieved_goal", "desired_goal"}:
        env.close()
        raise UnsupportedEnvError(env_id)
    return env


def segment_sizes(env: gym.Env[Any, Any]) -> SegmentSizes:
    """Sizes of a goal env's vectors: ``observation``, the goal (``desired_goal``, as long as ``achieved_goal``)
    and the action, as its spec announces them."""
    observation_space: Any = env.observation_space
    action_space: Any = env.action_space
    return SegmentSizes(
        observation=int(observation_space["observation"].shape[0]),
        goal=int(observation_space["desired_goal"].shape[0]),
        action=int(action_space.shape[0]),
    )


def default_sim_id(env_id: str) -> str:
    """``FetchPush-v4`` → ``fetch_push_0``; ``HandManipulateBlockRotateZ-v1`` → ``hand_manipulate_block_rotate_z_0``."""
    base = env_id.split("-")[0].replace("_", "")
    snake = re.sub(r"(?<=[a-z0-9])(?=[A-Z])|(?<=[A-Z])(?=[A-Z][a-z])", "_", base).lower()
    return f"{snake}_0"[:63]
