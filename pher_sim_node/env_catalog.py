"""What each goal env shows on the contract beyond its spaces: action names, robot joints and reward bounds.

The paper's envs (gymnasium-robotics 1.4.2 with mujoco 3.11) keep fixed rules:

- Fetch: ``FetchReach-v4``, ``FetchPush-v4``, ``FetchPickAndPlace-v4``, ``FetchSlide-v4`` and their ``Dense``
  reward variants. Action names ``dx, dy, dz, gripper`` (Cartesian gripper displacement and finger command).
- ShadowHand block: ``HandManipulateBlock-v1`` and every variant of that family (``RotateZ``, ``RotateXYZ``,
  ``RotateParallel``, ``Full``, ``_BooleanTouchSensors``, ``_ContinuousTouchSensors``, ``Dense``).
  Action names are the MuJoCo actuator names (20 position targets).
- Joints: the robot's real MuJoCo joint names, every hinge or slide joint whose name starts with ``robot0:``
  (the object's and the target's free joints are not part of the robot).
- Reward bounds ``(-1, 0)``: the sparse reward's values, which the DDPG target clip has always assumed for them.

Any other goal env:

- action names: the unwrapped env's attribute ``action_names`` (a sequence of strings, one per action
  dimension) if it has one, else ``a0 … a<N-1>``;
- joints: every hinge or slide joint of ``unwrapped.model`` when ``unwrapped.model`` is a ``mujoco.MjModel``
  and ``unwrapped.data`` a ``mujoco.MjData`` (named ``joint<i>`` where the model leaves a joint unnamed);
  otherwise none, and the sim publishes no joint_states topic (its spec says ``joint_states: false``);
- reward bounds: the unwrapped env's attribute ``reward_bounds`` ``(low, high)`` if it has one (an infinite
  side is unbounded), else what :func:`probe_reward_bounds` finds.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum
from typing import Any

import mujoco
import numpy as np
import numpy.typing as npt

FETCH_PATTERN = re.compile(r"^Fetch(Reach|Push|PickAndPlace|Slide)(Dense)?-v4$")
HAND_PATTERN = re.compile(
    r"^HandManipulateBlock(RotateZ|RotateXYZ|RotateParallel|Full)?"
    r"(_BooleanTouchSensors|_ContinuousTouchSensors)?(Dense)?-v1$"
)
ROBOT_JOINT_PREFIX = "robot0:"
FETCH_ACTION_NAMES = ("dx", "dy", "dz", "gripper")
PAPER_REWARD_BOUNDS = (-1.0, 0.0)
ACTION_NAMES_ATTRIBUTE = "action_names"
"""The unwrapped env's attribute that names its action dimensions."""
REWARD_BOUNDS_ATTRIBUTE = "reward_bounds"
"""The unwrapped env's attribute ``(low, high)`` that bounds every reward it gives."""
PROBE_OFFSETS = (1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0, 1000.0)
"""Distances (per goal coordinate) between the achieved and the desired goal of the reward probe."""


class Family(Enum):
    """Which robot of the paper an env id drives."""

    FETCH = "fetch"
    HAND = "hand"


def family_of(env_id: str) -> Family | None:
    """The paper family of a bare env id, or None for any other env."""
    if FETCH_PATTERN.match(env_id):
        return Family.FETCH
    if HAND_PATTERN.match(env_id):
        return Family.HAND
    return None


@dataclass(frozen=True)
class RobotJoints:
    """Index maps from the robot's joints into MuJoCo's ``qpos``, ``qvel`` and ``qfrc_actuator``."""

    names: tuple[str, ...]
    qpos_index: npt.NDArray[np.intp]
    dof_index: npt.NDArray[np.intp]


def has_mujoco_model(unwrapped: Any) -> bool:
    """``unwrapped.model`` is a ``mujoco.MjModel`` and ``unwrapped.data`` a ``mujoco.MjData``."""
    model, data = getattr(unwrapped, "model", None), getattr(unwrapped, "data", None)
    return isinstance(model, mujoco.MjModel) and isinstance(data, mujoco.MjData)


def robot_joints(model: Any, prefix: str = ROBOT_JOINT_PREFIX) -> RobotJoints:
    """The hinge and slide joints (one qpos and one dof each) whose name starts with ``prefix``, in model order."""
    names: list[str] = []
    qpos: list[int] = []
    dofs: list[int] = []
    one_dof = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    for joint in range(int(model.njnt)):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, joint) or ("" if prefix else f"joint{joint}")
        if name.startswith(prefix) and int(model.jnt_type[joint]) in one_dof:
            names.append(name)
            qpos.append(int(model.jnt_qposadr[joint]))
            dofs.append(int(model.jnt_dofadr[joint]))
    return RobotJoints(tuple(names), np.asarray(qpos, dtype=np.intp), np.asarray(dofs, dtype=np.intp))


def env_joints(env_id: str, unwrapped: Any) -> RobotJoints | None:
    """The joints joint_states reports: the paper robot's, every 1-dof joint of another MuJoCo env, else None."""
    if not has_mujoco_model(unwrapped):
        return None
    return robot_joints(unwrapped.model, ROBOT_JOINT_PREFIX if family_of(env_id) is not None else "")


def action_names(env_id: str, unwrapped: Any, action_size: int) -> tuple[str, ...]:
    """Fetch: ``dx, dy, dz, gripper``; Hand: the MuJoCo actuator names; others: ``action_names`` or ``a<i>``.

    ValueError (naming the count) when the names do not match the action size."""
    family = family_of(env_id)
    names: tuple[str, ...]
    if family is Family.FETCH:
        names = FETCH_ACTION_NAMES
    elif family is Family.HAND:
        model = unwrapped.model
        names = tuple(
            mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, i) or f"actuator_{i}" for i in range(int(model.nu))
        )
    elif hasattr(unwrapped, ACTION_NAMES_ATTRIBUTE):
        declared = getattr(unwrapped, ACTION_NAMES_ATTRIBUTE)
        if isinstance(declared, str) or not isinstance(declared, Sequence):
            raise ValueError(f"env attribute {ACTION_NAMES_ATTRIBUTE} must be a sequence of strings, got {declared!r}")
        names = tuple(declared)
        if not all(isinstance(name, str) and name for name in names):
            raise ValueError(f"env attribute {ACTION_NAMES_ATTRIBUTE} must hold non-empty strings, got {names!r}")
    else:
        names = tuple(f"a{i}" for i in range(action_size))
    if len(names) != action_size:
        source = family.value if family is not None else f"env attribute {ACTION_NAMES_ATTRIBUTE}"
        raise ValueError(f"{source}: {len(names)} action names for an action of size {action_size}")
    return names


def step_seconds(unwrapped: Any) -> float:
    """Simulated seconds per env step: ``unwrapped.dt`` (gymnasium's MuJoCo envs), else ``1 / render_fps`` of the
    env's metadata, else 1.0 (an env that states neither has no time scale of its own)."""
    dt = getattr(unwrapped, "dt", None)
    if isinstance(dt, int | float) and not isinstance(dt, bool) and math.isfinite(dt) and dt > 0:
        return float(dt)
    fps = getattr(unwrapped, "metadata", {}).get("render_fps")
    if isinstance(fps, int | float) and not isinstance(fps, bool) and math.isfinite(fps) and fps > 0:
        return 1.0 / float(fps)
    return 1.0


def reward_bounds(env_id: str, unwrapped: Any, goal_size: int) -> tuple[float, float] | None:
    """``(low, high)`` bounding every reward of the env, or None when unknown (see the module docstring)."""
    if family_of(env_id) is not None:
        return PAPER_REWARD_BOUNDS
    if hasattr(unwrapped, REWARD_BOUNDS_ATTRIBUTE):
        declared = getattr(unwrapped, REWARD_BOUNDS_ATTRIBUTE)
        try:
            low, high = (float(v) for v in declared)
        except (TypeError, ValueError):
            raise ValueError(f"env attribute {REWARD_BOUNDS_ATTRIBUTE} must be (low, high), got {declared!r}") from None
        if math.isnan(low) or math.isnan(high) or low > high:
            raise ValueError(f"env attribute {REWARD_BOUNDS_ATTRIBUTE} must have low <= high, got {declared!r}")
        return low, high
    return probe_reward_bounds(unwrapped.compute_reward, goal_size)


def probe_reward_bounds(compute_reward: Any, goal_size: int) -> tuple[float, float] | None:
    """The bounds of a sparse reward, found by asking the env's own ``compute_reward``; None for any other.

    One batch: an achieved goal ``g`` (standard normal, a fixed seed) paired with itself (the reward of
    success, ``r_hit``) and with ``g + s·1`` for every ``s`` in :data:`PROBE_OFFSETS` (up to 1000 per
    coordinate, far beyond any success threshold: ``r_miss``). If the rewards take exactly two values, the
    reward is taken as sparse, ``r ∈ {r_hit, r_miss}``, and its bounds are ``(min, max)`` of them
    (Fetch: ``(-1, 0)``; PointMaze: ``(0, 1)``). More values mean a shaped (dense) reward with no bound the
    probe could trust, and one value a reward that does not depend on the goal: both give None (no clip).
    """
    goal = np.random.default_rng(0).standard_normal(goal_size)
    offsets = np.asarray((0.0, *PROBE_OFFSETS))
    achieved = np.repeat(goal[None], offsets.size, axis=0)
    desired = achieved + offsets[:, None]
    rewards = np.asarray(compute_reward(achieved, desired, {}), dtype=np.float64).reshape(-1)
    values = np.unique(rewards)
    if values.size != 2 or not np.isfinite(values).all():
        return None
    return float(values[0]) + 0.0, float(values[1]) + 0.0  # + 0.0: a reward of -0.0 bounds as 0.0
