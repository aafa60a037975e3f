"""PlanarReach-v0: a planar two-link arm whose fingertip must reach a goal point; a goal env from scratch.

Copy this module to start a task of your own. Importing it registers ``PlanarReach-v0`` with gymnasium
(``gymnasium.make("PlanarReach-v0")`` after ``import examples.planar_reach``), which is what the stack's
``--env-module examples.planar_reach`` / ``env_module:=examples.planar_reach`` (or the id
``examples.planar_reach:PlanarReach-v0``) does before it makes the env.

The model (:data:`XML`): two hinge joints ``shoulder`` and ``elbow`` in the x-y plane, links of
:data:`LINK_LENGTH` m each, driven by stiff, damped position servos. The fingertip reaches the disc of radius
``2 L`` around the shoulder.

Action ``a in [-1, 1]^2``: a fingertip displacement ``ACTION_SCALE * a`` (m) in x and y, as Fetch's gripper
displacement. One damped-least-squares step of the arm's inverse kinematics turns it into joint increments,

    dq = clip(J^T (J J^T + λ² I)^-1 ACTION_SCALE a, -MAX_JOINT_STEP, MAX_JOINT_STEP),

the servos' targets are ``q + dq``, held for ``FRAME_SKIP`` physics steps of ``TIMESTEP`` s
(``dt = FRAME_SKIP * TIMESTEP``).

Observation (8): ``cos q1, sin q1, cos q2, sin q2, q1' dt, q2' dt, fingertip x, fingertip y``.
``achieved_goal`` (2): the fingertip's x, y. ``desired_goal`` (2): the fingertip position of random joint
angles ``q1 ~ U(-π, π)``, ``q2 ~ U(GOAL_ELBOW_RANGE)`` (reachable with the elbow bent the start's way, away
from the straight and the folded arm), at least :data:`MIN_GOAL_DISTANCE` from the start. The start: the
elbow bent to ``π/2``, each joint off by ``U(-0.1, 0.1)``.

Reward, sparse as in gymnasium-robotics' Fetch tasks, vectorised over a leading batch axis:

    r(ag, g) = -1[ ||ag - g||_2 > DISTANCE_THRESHOLD ]   in {-1, 0}

``info["is_success"] = 1.0`` exactly when the reward is 0. Episodes never terminate; the time limit
(``max_episode_steps = 50``) truncates them.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
import numpy.typing as npt
from gymnasium import spaces

ENV_ID = "PlanarReach-v0"
MAX_EPISODE_STEPS = 50
LINK_LENGTH = 0.1
"""Length of each link (m)."""
DISTANCE_THRESHOLD = 0.03
"""The fingertip is at the goal within this distance (m)."""
MIN_GOAL_DISTANCE = 0.05
"""A goal is drawn again until it is this far from the start position (m)."""
ACTION_SCALE = 0.05
"""Fingertip displacement (m) of an action of 1."""
MAX_JOINT_STEP = 0.5
"""Largest joint increment (rad) of one step."""
DAMPING = 0.01
"""λ of the damped least squares (m)."""
GOAL_ELBOW_RANGE = (0.3, 2.8)
"""Elbow angles (rad) the goals are drawn from."""
TIMESTEP = 0.004
FRAME_SKIP = 10

XML = f"""
<mujoco model="planar_reach">
  <option timestep="{TIMESTEP}" gravity="0 0 0" integrator="implicitfast"/>
  <default>
    <joint damping="0.5" armature="0.002"/>
    <geom contype="0" conaffinity="0" rgba="0.3 0.5 0.8 1"/>
    <position kp="30.0" ctrllimited="false"/>
  </default>
  <worldbody>
    <light pos="0 0 1"/>
    <geom name="table" type="plane" size="0.3 0.3 0.01" rgba="0.9 0.9 0.9 1"/>
    <body name="upper_arm" pos="0 0 0.01">
      <joint name="shoulder" type="hinge" axis="0 0 1"/>
      <geom type="capsule" fromto="0 0 0 {LINK_LENGTH} 0 0" size="0.01" mass="0.1"/>
      <body name="forearm" pos="{LINK_LENGTH} 0 0">
        <joint name="elbow" type="hinge" axis="0 0 1"/>
        <geom type="capsule" fromto="0 0 0 {LINK_LENGTH} 0 0" size="0.008" mass="0.05"/>
        <site name="fingertip" pos="{LINK_LENGTH} 0 0" size="0.01" rgba="0.9 0.2 0.2 1"/>
      </body>
    </body>
    <site name="goal" pos="0 0 0.01" size="0.012" rgba="0.2 0.9 0.2 0.6"/>
  </worldbody>
  <actuator>
    <position name="shoulder" joint="shoulder"/>
    <position name="elbow" joint="elbow"/>
  </actuator>
</mujoco>
"""

FloatArray = npt.NDArray[np.float64]


def fingertip_position(angles: FloatArray) -> FloatArray:
    """Forward kinematics: the fingertip's x, y for joint angles ``(..., 2)``."""
    q1, q2 = angles[..., 0], angles[..., 1]
    x = LINK_LENGTH * (np.cos(q1) + np.cos(q1 + q2))
    y = LINK_LENGTH * (np.sin(q1) + np.sin(q1 + q2))
    return np.stack([x, y], axis=-1)


def fingertip_jacobian(angles: FloatArray) -> FloatArray:
    """``d fingertip / d (q1, q2)`` (2 x 2) at joint angles ``(2,)``."""
    q1, q12 = angles[0], angles[0] + angles[1]
    rows = [[-np.sin(q1) - np.sin(q12), -np.sin(q12)], [np.cos(q1) + np.cos(q12), np.cos(q12)]]
    return LINK_LENGTH * np.array(rows, dtype=np.float64)


class PlanarReachEnv(gym.Env[dict[str, Any], npt.NDArray[Any]]):
    """The goal env of the module docstring."""

    metadata: dict[str, Any] = {  # noqa: RUF012 - as gymnasium.Env declares it
        "render_modes": ["rgb_array"],
        "render_fps": round(1.0 / (TIMESTEP * FRAME_SKIP)),
    }
    action_names = ("dx", "dy")
    """Names of the action's dimensions (the stack's spec reads them)."""

    def __init__(self, render_mode: str | None = None, width: int = 240, height: int = 240) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.model = mujoco.MjModel.from_xml_string(XML)
        self.data = mujoco.MjData(self.model)
        self.dt = TIMESTEP * FRAME_SKIP
        self._fingertip = self.model.site("fingertip").id
        self._goal_site = self.model.site("goal").id
        self._size = (width, height)
        self._renderer: mujoco.Renderer | None = None
        self.goal: FloatArray = np.zeros(2)
        bound = np.inf
        self.observation_space = spaces.Dict(
            {
                "observation": spaces.Box(-bound, bound, shape=(8,), dtype=np.float64),
                "achieved_goal": spaces.Box(-bound, bound, shape=(2,), dtype=np.float64),
                "desired_goal": spaces.Box(-bound, bound, shape=(2,), dtype=np.float64),
            }
        )
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    # ---- gymnasium API --------------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, FloatArray], dict[str, Any]]:
        """The elbow bent to π/2, each joint off by ``U(-0.1, 0.1)``, at rest; a new reachable goal."""
        super().reset(seed=seed)
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = np.array([0.0, np.pi / 2]) + self.np_random.uniform(-0.1, 0.1, size=2)
        self.data.ctrl[:] = self.data.qpos
        mujoco.mj_forward(self.model, self.data)
        start = self._achieved_goal()
        while True:
            angles = np.array([self.np_random.uniform(-np.pi, np.pi), self.np_random.uniform(*GOAL_ELBOW_RANGE)])
            goal = fingertip_position(angles)
            if np.linalg.norm(goal - start) >= MIN_GOAL_DISTANCE:
                break
        self.goal = goal
        self.model.site_pos[self._goal_site, :2] = goal
        mujoco.mj_forward(self.model, self.data)  # the goal marker's world position, for rendering
        observation = self._observation()
        return observation, {"is_success": self._success(observation["achieved_goal"])}

    def step(self, action: FloatArray) -> tuple[dict[str, FloatArray], float, bool, bool, dict[str, Any]]:
        """Servo targets ``q + dq`` (module docstring), held for ``FRAME_SKIP`` physics steps."""
        action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        jacobian = fingertip_jacobian(self.data.qpos)
        displacement = ACTION_SCALE * action
        dq = jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + DAMPING**2 * np.eye(2), displacement)
        self.data.ctrl[:] = self.data.qpos + np.clip(dq, -MAX_JOINT_STEP, MAX_JOINT_STEP)
        mujoco.mj_step(self.model, self.data, nstep=FRAME_SKIP)
        observation = self._observation()
        info = {"is_success": self._success(observation["achieved_goal"])}
        reward = float(self.compute_reward(observation["achieved_goal"], self.goal, info))
        return observation, reward, False, False, info

    def compute_reward(self, achieved_goal: FloatArray, desired_goal: FloatArray, info: Any) -> FloatArray:
        """``-1[||ag - g|| > DISTANCE_THRESHOLD]`` over the last axis; shape ``(B,)`` for inputs ``(B, 2)``."""
        distance = np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal), axis=-1)
        reward: FloatArray = -(distance > DISTANCE_THRESHOLD).astype(np.float64)
        return reward

    def render(self) -> npt.NDArray[np.uint8] | None:
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, height=self._size[1], width=self._size[0])
        camera = mujoco.MjvCamera()
        camera.lookat[:] = (0.0, 0.0, 0.0)
        camera.distance, camera.elevation, camera.azimuth = 0.7, -90.0, 90.0
        self._renderer.update_scene(self.data, camera)
        frame: npt.NDArray[np.uint8] = self._renderer.render()
        return frame

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ---- helpers --------------------------------------------------------------------------------------
    def _achieved_goal(self) -> FloatArray:
        return np.array(self.data.site_xpos[self._fingertip, :2], dtype=np.float64)

    def _observation(self) -> dict[str, FloatArray]:
        q = self.data.qpos
        observation = np.concatenate(
            [np.cos(q[:1]), np.sin(q[:1]), np.cos(q[1:2]), np.sin(q[1:2]), self.data.qvel * self.dt,
             self._achieved_goal()]
        )  # fmt: skip
        return {"observation": observation, "achieved_goal": self._achieved_goal(), "desired_goal": self.goal.copy()}

    def _success(self, achieved_goal: FloatArray) -> float:
        return float(np.linalg.norm(achieved_goal - self.goal) <= DISTANCE_THRESHOLD)


if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point=f"{__name__}:PlanarReachEnv", max_episode_steps=MAX_EPISODE_STEPS)
