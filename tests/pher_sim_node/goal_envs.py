"""Goal envs registered by importing this module (``--env-module tests.pher_sim_node.goal_envs``).

- ``PherTestPointReach-v0``: a tiny pure-numpy goal env (no MuJoCo): a point in the unit square moved by
  ``0.2·action`` per step toward a random goal, sparse reward ``-(‖achieved - desired‖ >= 0.1)``, 15 steps,
  action names ``("vx", "vy")`` from the ``action_names`` attribute. Learns within a few epochs.
- ``PherTestFetchReach-v0``: gymnasium-robotics' FetchReach class under an id the catalog does not know, so it
  takes the rules of any MuJoCo goal env (``a0..a3``, every 1-dof joint, probed reward bounds).
- ``PherTestBad<Flaw>-v0``: one deliberately bad env per rule of :mod:`pher_sim_node.envs`, see ``FLAWS``.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
THRESHOLD = 0.1
STEPS = 15


class PointReachEnv(gym.Env[Any, Any]):
    """A point ``p ∈ [0, 1]²``, ``p ← clip(p + 0.2 a)``; success when ``‖p - g‖ < 0.1``."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": [], "render_fps": 10}  # type: ignore[misc]
    action_names: tuple[str, ...] = ("vx", "vy")

    def __init__(self) -> None:
        box = gym.spaces.Box(0.0, 1.0, (2,), np.float64)
        self.observation_space = gym.spaces.Dict({"observation": box, "achieved_goal": box, "desired_goal": box})
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.position = np.zeros(2)
        self.goal = np.zeros(2)

    def _observation(self) -> dict[str, FloatArray]:
        return {"observation": self.position.copy(), "achieved_goal": self.position.copy(),
                "desired_goal": self.goal.copy()}  # fmt: skip

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        super().reset(seed=seed)
        self.position = self.np_random.uniform(0.0, 1.0, 2)
        self.goal = self.np_random.uniform(0.0, 1.0, 2)
        return self._observation(), {}

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        self.position = np.clip(self.position + 0.2 * np.asarray(action, np.float64), 0.0, 1.0)
        reward = float(self.compute_reward(self.position, self.goal, {}))
        return self._observation(), reward, False, False, {"is_success": float(reward == 0.0)}

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> Any:
        distance = np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal), axis=-1)
        return -(distance >= THRESHOLD).astype(np.float64)


class FlawedGoalEnv(PointReachEnv):
    """PointReach with one flaw (``FLAWS``) that a rule of the env factory refuses."""

    def __init__(self, flaw: str) -> None:
        super().__init__()
        self.flaw = flaw
        box = gym.spaces.Box(0.0, 1.0, (2,), np.float64)
        if flaw == "make_fails":
            raise RuntimeError("this env cannot be built")
        if flaw == "no_dict":
            self.observation_space = box
        if flaw == "no_achieved_goal":
            self.observation_space = gym.spaces.Dict({"observation": box, "desired_goal": box})
        if flaw == "discrete_goal":
            self.observation_space = gym.spaces.Dict({"observation": box, "achieved_goal": box,
                                                      "desired_goal": gym.spaces.Discrete(3)})  # fmt: skip
        if flaw == "goal_shapes":
            self.observation_space = gym.spaces.Dict({"observation": box, "achieved_goal": box,
                                                      "desired_goal": gym.spaces.Box(0.0, 1.0, (3,))})  # fmt: skip
        if flaw == "discrete_action":
            self.action_space = gym.spaces.Discrete(4)
        if flaw == "infinite_action":
            self.action_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
        if flaw == "action_names":
            self.action_names = ("vx", "vy", "vz")

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> Any:
        reward = super().compute_reward(achieved_goal, desired_goal, info)
        return float(np.sum(reward)) if self.flaw == "scalar_reward" else reward

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        observation, reward, terminated, truncated, info = super().step(action)
        return observation, reward, terminated, truncated, {} if self.flaw == "no_success" else info


class NoComputeRewardEnv(gym.Env[Any, Any]):
    """A goal env's spaces without compute_reward."""

    def __init__(self) -> None:
        box = gym.spaces.Box(0.0, 1.0, (2,), np.float64)
        self.observation_space = gym.spaces.Dict({"observation": box, "achieved_goal": box, "desired_goal": box})
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)


FLAWS = {
    "make_fails": "gym.make failed: RuntimeError: this env cannot be built",
    "no_dict": "observation space is Box, not a Dict of observation, achieved_goal, desired_goal",
    "no_achieved_goal": "observation space has no 'achieved_goal'",
    "discrete_goal": "observation space's 'desired_goal' is Discrete, not a Box",
    "goal_shapes": "'achieved_goal' has shape (2,), 'desired_goal' (3,)",
    "discrete_action": "action space is Discrete, not a Box",
    "infinite_action": "action space bounds",
    "scalar_reward": "compute_reward is not vectorised: it returned shape () for a batch of 4",
    "action_names": "env attribute action_names: 3 action names for an action of size 2",
    "no_success": "info has no success signal after a step (neither 'is_success' nor 'success'",
}
"""Flaw → the message (a part of its one line) that refuses ``PherTestBad<Flaw>-v0``."""


def bad_id(flaw: str) -> str:
    return "PherTestBad" + "".join(part.title() for part in flaw.split("_")) + "-v0"


def _register() -> None:
    gym.register("PherTestPointReach-v0", entry_point=f"{__name__}:PointReachEnv", max_episode_steps=STEPS)
    gym.register("PherTestFetchReach-v0", entry_point="gymnasium_robotics.envs.fetch.reach:MujocoFetchReachEnv",
                 max_episode_steps=50)  # fmt: skip
    for flaw in FLAWS:
        gym.register(
            bad_id(flaw), entry_point=f"{__name__}:FlawedGoalEnv", max_episode_steps=STEPS, kwargs={"flaw": flaw}
        )
    gym.register("PherTestBadNoComputeReward-v0", entry_point=f"{__name__}:NoComputeRewardEnv", max_episode_steps=STEPS)
    gym.register("PherTestBadNoMaxSteps-v0", entry_point=f"{__name__}:PointReachEnv")


if "PherTestPointReach-v0" not in gym.registry:
    _register()
