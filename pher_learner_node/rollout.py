"""In-process rollouts: N gymnasium-robotics envs stepped in lockstep with batched actions.

All N envs run one episode of ``max_episode_steps`` at the same time; the caller's
``act(observation[N, obs], desired_goal[N, goal]) -> action[N, act]`` is called once per step.
Each env's first reset is seeded (``seeds[i]``); later resets continue its own RNG. The full
MuJoCo integration state and each env's RNG are exposed by :meth:`LockstepEnvs.state` so that a
resumed run continues bit-for-bit. (Fetch's reset calls ``mj_resetData``, so there the RNG alone
determines the next episode; the MuJoCo state is saved too, cheaply, for envs whose reset keeps
some of it.)
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
import numpy.typing as npt

from pher_learner_node.episode import Episode, EpisodeDims
from pher_learner_node.replay.her import ComputeReward

ActFunction = Callable[[npt.NDArray[np.float64], npt.NDArray[np.float64]], npt.NDArray[Any]]
_MJ_STATE = mujoco.mjtState.mjSTATE_INTEGRATION


def make_env(env_id: str, **kwargs: Any) -> gym.Env[Any, Any]:
    """``gym.make`` after registering the gymnasium-robotics envs."""
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    return gym.make(env_id, **kwargs)


@dataclass(frozen=True)
class TaskInfo:
    """What the learner needs to know about a task."""

    dims: EpisodeDims
    max_episode_steps: int
    compute_reward: ComputeReward


def task_info(env: gym.Env[Any, Any]) -> TaskInfo:
    """Dims, episode length and the env's own vectorized ``compute_reward``."""
    space = env.observation_space
    assert isinstance(space, gym.spaces.Dict)
    dims = EpisodeDims(
        observation=int(space["observation"].shape[0]),  # type: ignore[index]
        goal=int(space["desired_goal"].shape[0]),  # type: ignore[index]
        action=int(env.action_space.shape[0]),  # type: ignore[index]
    )
    steps = env.spec.max_episode_steps if env.spec is not None else None
    if steps is None:
        raise ValueError("env has no max_episode_steps")
    return TaskInfo(dims, int(steps), env.unwrapped.compute_reward)  # type: ignore[attr-defined]


class LockstepEnvs:
    """``count`` envs of one id, run episode by episode in lockstep."""

    def __init__(self, env_id: str, seeds: Sequence[int]) -> None:
        self.envs = [make_env(env_id) for _ in seeds]
        self.seeds = list(seeds)
        self.info = task_info(self.envs[0])
        self._seeded = False

    def __len__(self) -> int:
        return len(self.envs)

    def run(self, act: ActFunction) -> tuple[list[Episode], npt.NDArray[np.float64]]:
        """One episode per env; returns the episodes and each one's final is_success."""
        dims, steps, n = self.info.dims, self.info.max_episode_steps, len(self.envs)
        observation = np.zeros((n, steps + 1, dims.observation))
        achieved = np.zeros((n, steps + 1, dims.goal))
        desired = np.zeros((n, steps, dims.goal))
        actions = np.zeros((n, steps, dims.action))
        reward = np.zeros((n, steps))
        success = np.zeros((n, steps))
        goal_now = np.zeros((n, dims.goal))
        for i, env in enumerate(self.envs):
            obs, _ = env.reset(seed=None if self._seeded else self.seeds[i])
            observation[i, 0], achieved[i, 0], goal_now[i] = (
                obs["observation"],
                obs["achieved_goal"],
                obs["desired_goal"],
            )
        self._seeded = True
        for t in range(steps):
            desired[:, t] = goal_now
            action = np.asarray(act(observation[:, t], goal_now), dtype=np.float64)
            actions[:, t] = action
            for i, env in enumerate(self.envs):
                obs, r, _, _, info = env.step(action[i])
                observation[i, t + 1], achieved[i, t + 1] = obs["observation"], obs["achieved_goal"]
                goal_now[i] = obs["desired_goal"]
                reward[i, t] = r
                success[i, t] = float(info.get("is_success", 0.0))
        episodes = [
            Episode(observation[i], achieved[i], desired[i], actions[i], reward[i], success[i]) for i in range(n)
        ]
        return episodes, success[:, -1].copy()

    def state(self) -> dict[str, object]:
        """Per env: RNG state and MuJoCo integration state (call between episodes)."""
        states: list[dict[str, object]] = []
        for env in self.envs:
            base = env.unwrapped
            model, data = base.model, base.data  # type: ignore[attr-defined]
            mj_state = np.zeros(mujoco.mj_stateSize(model, _MJ_STATE))
            mujoco.mj_getState(model, data, mj_state, _MJ_STATE)
            states.append({"rng": base.np_random.bit_generator.state, "mujoco": mj_state})
        return {"seeded": self._seeded, "envs": states}

    def load_state(self, state: dict[str, Any]) -> None:
        if len(state["envs"]) != len(self.envs):
            raise ValueError(f"env state for {len(state['envs'])} envs, have {len(self.envs)}")
        for env, env_state in zip(self.envs, state["envs"], strict=True):
            base = env.unwrapped
            if not self._seeded:
                env.reset(seed=0)  # initialise wrappers (order enforcing) before restoring
            generator = np.random.Generator(np.random.PCG64())
            generator.bit_generator.state = env_state["rng"]
            base.np_random = generator
            mujoco.mj_setState(base.model, base.data, np.asarray(env_state["mujoco"], np.float64), _MJ_STATE)  # type: ignore[attr-defined]
        self._seeded = bool(state["seeded"])

    def close(self) -> None:
        for env in self.envs:
            env.close()
