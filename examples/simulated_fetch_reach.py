"""A filled-in :class:`~pher_sim_node.robot.Robot`: FetchReach's MuJoCo physics as "hardware" behind the bridge.

Start here when you write the class for your robot (docs/your_robot.md). Each method does what a real robot's
would, with gymnasium-robotics' ``FetchReach-v4`` in place of the arm:

- ``reset``: the env's reset (a real robot: drive to the home pose and wait until it is there);
- ``next_goal``: the goal the reset drew (a real robot: a goal from a topic, a list, or drawn like the env's);
- ``apply``: one env step with the action, i.e. one ``dt = 0.04 s`` of physics per bridge tick: at the bridge's
  ``rate_hz:=25`` the simulated arm moves in real time, and it does not move at all while ``apply`` is not called
  (the e-stop, or no command yet), like an arm whose controller holds its pose;
- ``observe`` / ``achieved_goal``: the env's observation and gripper position after the last step;
- ``compute_reward`` / ``is_success``: the env's own ``compute_reward`` (Fetch's success is a reward of 0).

Run it behind the bridge (with a FetchReach policy file on the other side, docs/deploy.md §3)::

    python -m pher_sim_node.robot_bridge_node --ros-args \\
        -p robot:=examples.simulated_fetch_reach:SimulatedFetchReach -p sim_id:=reach_robot -p rate_hz:=25.0
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import gymnasium_robotics
import numpy as np

from pher_msgs_py.labelled import FloatArray
from pher_sim_node.robot import Robot, RobotSpec

gym.register_envs(gymnasium_robotics)
ENV_ID = "FetchReach-v4"


class SimulatedFetchReach(Robot):
    """FetchReach-v4 stepped once per :meth:`apply` (module docstring)."""

    def __init__(self, node: Any = None) -> None:
        """``node``: the bridge's rclpy node (unused here; a real robot subscribes to its driver with it)."""
        self.env = gym.make(ENV_ID)
        self._fetch: Any = self.env.unwrapped
        space: Any = self.env.observation_space
        action_space: Any = self.env.action_space
        self.spec = RobotSpec(
            env_id=ENV_ID,
            observation_size=int(space["observation"].shape[0]),
            goal_size=int(space["desired_goal"].shape[0]),
            action_names=("dx", "dy", "dz", "gripper"),
            action_low=tuple(float(v) for v in action_space.low),
            action_high=tuple(float(v) for v in action_space.high),
            max_episode_steps=int(self.env.spec.max_episode_steps or 50) if self.env.spec is not None else 50,
        )
        self._observation: dict[str, FloatArray] = {}
        self.applied = 0
        """How many actions the hardware received."""

    def reset(self, seed: int | None) -> None:
        self._observation, _ = self.env.reset(seed=seed)

    def next_goal(self) -> FloatArray:
        return np.asarray(self._observation["desired_goal"], dtype=np.float64)

    def apply(self, action: FloatArray) -> None:
        # The time limit is the bridge's (its max_episode_steps); the env's own would end the episode first.
        self._observation, _, _, _, _ = self._fetch.step(action)
        self.applied += 1

    def observe(self) -> FloatArray:
        return np.asarray(self._observation["observation"], dtype=np.float64)

    def achieved_goal(self) -> FloatArray:
        return np.asarray(self._observation["achieved_goal"], dtype=np.float64)

    def compute_reward(self, achieved_goal: FloatArray, desired_goal: FloatArray) -> float:
        return float(self._fetch.compute_reward(achieved_goal, desired_goal, {}))

    def is_success(self, achieved_goal: FloatArray, desired_goal: FloatArray) -> bool:
        return self.compute_reward(achieved_goal, desired_goal) == 0.0

    def close(self) -> None:
        self.env.close()
