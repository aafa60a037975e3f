"""In-process rollouts: N goal envs (any the env factory :mod:`pher_sim_node.envs` serves) stepped in lockstep.

Each env is made by :func:`pher_sim_node.envs.make_env` from an env reference (``ID`` or ``MODULE:ID``, the
form :attr:`pher_learner_node.config.TrainConfig.env_ref` gives), in this process or an env worker's, and its
step's success is read through :func:`pher_sim_node.envs.success_of`, as the sim reads it.

All N envs run one episode of ``max_episode_steps`` at the same time; the caller's
``act(observation[N, obs], desired_goal[N, goal]) -> action[N, act]`` is called once per step.
Each env's first reset is seeded (``seeds[i]``); later resets continue its own RNG.
An env whose ``step`` raises or returns a non-finite observation or reward fails for the rest of its episode,
as a sim abandons such an episode (docs/sim_node.md, *Env failures*): it is not stepped again until the next
reset, its rows repeat its last good observation, and :meth:`LockstepEnvs.run` leaves its episode out and
names it in ``last_failures``; the other envs' episodes are those of a run without the failure, bit for bit. The full
MuJoCo integration state and each env's RNG are exposed by :meth:`LockstepEnvs.state` so that a
resumed run continues bit-for-bit. (Fetch's reset calls ``mj_resetData``, so there the RNG alone
determines the next episode; the MuJoCo state is saved too, cheaply, for envs whose reset keeps
some of it.)

With ``processes = P > 1`` the N envs are split into P contiguous shares: this process steps the
first, and each other share is stepped by an :class:`~pher_learner_node.training.env_workers.EnvWorker`
process at the same time (physics on several cores). Each env is the same object with the same
seed and RNG wherever it runs, so the episodes, and :meth:`LockstepEnvs.state`, are the same bit
for bit for every P.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from typing import Any, Protocol

import gymnasium as gym
import mujoco
import numpy as np
import numpy.typing as npt

from pher_learner_node.episode import Episode, EpisodeDims
from pher_learner_node.replay.her import ComputeReward
from pher_learner_node.training.env_workers import EnvWorker
from pher_sim_node import env_catalog
from pher_sim_node.envs import make_env, success_of

ActFunction = Callable[[npt.NDArray[np.float64], npt.NDArray[np.float64]], npt.NDArray[Any]]
_MJ_STATE = mujoco.mjtState.mjSTATE_INTEGRATION
_OBS_KEYS = ("observation", "achieved_goal", "desired_goal")
StepArrays = tuple[npt.NDArray[np.float64], ...]
"""One array per quantity, a row per env: ``(observation, achieved_goal, desired_goal)`` after a
reset, plus ``(reward, is_success, failed)`` after a step (``failed`` 1.0 from an env's failed step on)."""


@dataclass(frozen=True)
class TaskInfo:
    """What the learner needs to know about a task."""

    dims: EpisodeDims
    max_episode_steps: int
    compute_reward: ComputeReward
    reward_bounds: tuple[float, float] | None = None
    """Bounds of every reward (:func:`pher_sim_node.env_catalog.reward_bounds`), for the TD target clip; None: unknown."""


def task_info(env: gym.Env[Any, Any]) -> TaskInfo:
    """Dims, episode length, the env's own vectorized ``compute_reward`` and its reward bounds."""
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
    unwrapped: Any = env.unwrapped
    bounds = env_catalog.reward_bounds(env.spec.id if env.spec is not None else "", unwrapped, dims.goal)
    return TaskInfo(dims, int(steps), unwrapped.compute_reward, bounds)


def _stack(records: Sequence[Mapping[str, npt.NDArray[Any]]]) -> StepArrays:
    """Per env's observation dict → ``(observation, achieved_goal, desired_goal)``, one row per env, float64."""
    return tuple(np.stack([obs[key] for obs in records]).astype(np.float64) for key in _OBS_KEYS)


class LocalEnvs:
    """The envs of one share, stepped here: one batched reset and step for all of them.

    ``start_*`` does the work, ``finish_*`` returns it (the interface of an
    :class:`~pher_learner_node.training.env_workers.EnvWorker`, whose ``start_*`` only sends a request).
    """

    def __init__(self, env_id: str, seeds: Sequence[int]) -> None:
        self.envs = [make_env(env_id) for _ in seeds]
        self.seeds = list(seeds)
        self.seeded = False
        self._result: tuple[npt.NDArray[np.float64], ...] | None = None
        self._last: list[Mapping[str, npt.NDArray[Any]]] = []
        """Each env's last good observation (the rows of a failed env repeat it)."""
        self.failures: list[str | None] = [None] * len(self.envs)
        """Per env: why it failed in the current episode (``"<type>: <message>"``), or None."""

    def __len__(self) -> int:
        return len(self.envs)

    def reset(self) -> StepArrays:
        """Reset every env (seeded the first time); ``(observation, achieved_goal, desired_goal)``."""
        records = []
        for i, env in enumerate(self.envs):
            obs, _ = env.reset(seed=None if self.seeded else self.seeds[i])
            records.append(obs)
        self.seeded = True
        self._last = records
        self.failures = [None] * len(self.envs)
        return _stack(records)

    def step(self, action: npt.NDArray[np.float64]) -> StepArrays:
        """Step env i with ``action[i]``; ``(observation, achieved_goal, desired_goal, reward, is_success, failed)``.

        An env that fails (module docstring) is not stepped again before the next reset."""
        count = len(self.envs)
        reward, success, failed = np.zeros(count), np.zeros(count), np.zeros(count)
        for i, env in enumerate(self.envs):
            if self.failures[i] is None:
                try:
                    obs, r, _, _, info = env.step(action[i])
                    if not (math.isfinite(float(r)) and all(np.isfinite(obs[key]).all() for key in _OBS_KEYS)):
                        raise ValueError(f"non-finite observation or reward (reward {r})")
                except Exception as error:  # MuJoCo, the env's Python, or the check above
                    self.failures[i] = f"{type(error).__name__}: {error}"
                else:
                    self._last[i] = obs
                    reward[i] = r
                    success[i] = success_of(info)
            failed[i] = float(self.failures[i] is not None)
        return (*_stack(self._last), reward, success, failed)

    def start_reset(self) -> None:
        self._result = self.reset()

    def start_step(self, action: npt.NDArray[np.float64]) -> None:
        self._result = self.step(action)

    def finish(self) -> StepArrays:
        result, self._result = self._result, None
        if result is None:
            raise RuntimeError("LocalEnvs.finish() without a start_reset() or start_step() before it")
        return result

    def failures_of_episode(self) -> list[str | None]:
        """Per env of this share: why it failed in the current episode, or None."""
        return list(self.failures)

    def state(self) -> list[dict[str, object]]:
        """Per env: RNG state and MuJoCo integration state (call between episodes). An env without a MuJoCo
        model has its RNG state alone: its reset must then determine its episode from the RNG."""
        states: list[dict[str, object]] = []
        for env in self.envs:
            base: Any = env.unwrapped
            state: dict[str, object] = {"rng": base.np_random.bit_generator.state}
            if env_catalog.has_mujoco_model(base):
                mj_state = np.zeros(mujoco.mj_stateSize(base.model, _MJ_STATE))
                mujoco.mj_getState(base.model, base.data, mj_state, _MJ_STATE)
                state["mujoco"] = mj_state
            states.append(state)
        return states

    def load_state(self, states: Sequence[Mapping[str, Any]], seeded: bool) -> None:
        for env, env_state in zip(self.envs, states, strict=True):
            base = env.unwrapped
            if not self.seeded:
                env.reset(seed=0)  # initialise wrappers (order enforcing) before restoring
            generator = np.random.Generator(np.random.PCG64())
            generator.bit_generator.state = env_state["rng"]
            base.np_random = generator
            if "mujoco" in env_state:
                mujoco.mj_setState(base.model, base.data, np.asarray(env_state["mujoco"], np.float64), _MJ_STATE)  # type: ignore[attr-defined]
        self.seeded = seeded

    def close(self) -> None:
        for env in self.envs:
            env.close()


class EnvShare(Protocol):
    """A share of the lockstep envs: :class:`LocalEnvs` or an ``EnvWorker``."""

    def __len__(self) -> int: ...
    def start_reset(self) -> None: ...
    def start_step(self, action: npt.NDArray[np.float64]) -> None: ...
    def finish(self) -> StepArrays: ...
    def failures_of_episode(self) -> list[str | None]: ...
    def state(self) -> list[dict[str, object]]: ...
    def load_state(self, states: Sequence[Mapping[str, Any]], seeded: bool) -> None: ...
    def close(self) -> None: ...


def _start_step(share: EnvShare, rows: slice, action: npt.NDArray[np.float64]) -> None:
    share.start_step(action[rows])


class LockstepEnvs:
    """``count`` envs of one id, run episode by episode in lockstep, over ``processes`` processes."""

    def __init__(self, env_id: str, seeds: Sequence[int], processes: int = 1) -> None:
        if not isinstance(processes, int) or processes < 1:
            raise ValueError(f"processes must be an int >= 1, got {processes!r}")
        if not seeds:
            raise ValueError("LockstepEnvs needs at least one env seed")
        shares = [
            list(share) for share in np.array_split(np.asarray(seeds, dtype=np.int64), min(processes, len(seeds)))
        ]
        self.local = LocalEnvs(env_id, [int(seed) for seed in shares[0]])
        self.envs = self.local.envs
        """The envs stepped in this process (all of them when ``processes`` is 1)."""
        self.seeds = list(seeds)
        self.info = task_info(self.envs[0])
        self.last_failures: list[tuple[int, str]] = []
        """The envs that failed in the last :meth:`run`: ``(seed, why)``; their episodes were left out."""
        self.shares: list[EnvShare] = [self.local]
        if len(shares) > 1:
            try:
                for share in shares[1:]:
                    self.shares.append(EnvWorker(LocalEnvs, env_id, [int(seed) for seed in share]))
            except BaseException:
                self.close()
                raise
        bounds = np.cumsum([0, *map(len, self.shares)])
        self._rows = [slice(int(a), int(b)) for a, b in itertools.pairwise(bounds)]
        """The env rows of each share."""

    def __len__(self) -> int:
        return len(self.seeds)

    def _gather(self, start: Callable[[EnvShare, slice], None]) -> list[npt.NDArray[np.float64]]:
        """Start every share, the workers first (so that they step while this process steps its own
        share), then collect their arrays in env order."""
        for index in [*range(1, len(self.shares)), 0]:
            start(self.shares[index], self._rows[index])
        parts = [share.finish() for share in self.shares]
        return [np.concatenate(arrays) for arrays in zip(*parts, strict=True)]

    def run(self, act: ActFunction) -> tuple[list[Episode], npt.NDArray[np.float64]]:
        """One episode per env; returns the episodes (but those of envs that failed, see ``last_failures``)
        and each returned episode's final is_success. A failed env's episode counts in neither, as a sim's
        abandoned episode counts in none of the stack's success rates (the learner never stores it)."""
        dims, steps, n = self.info.dims, self.info.max_episode_steps, len(self.seeds)
        observation = np.zeros((n, steps + 1, dims.observation))
        achieved = np.zeros((n, steps + 1, dims.goal))
        desired = np.zeros((n, steps, dims.goal))
        actions = np.zeros((n, steps, dims.action))
        reward = np.zeros((n, steps))
        success = np.zeros((n, steps))
        failed = np.zeros(n)
        observation[:, 0], achieved[:, 0], goal_now = self._gather(lambda share, _: share.start_reset())
        for t in range(steps):
            desired[:, t] = goal_now
            action = np.asarray(act(observation[:, t], goal_now), dtype=np.float64)
            actions[:, t] = action
            result = self._gather(partial(_start_step, action=action))
            observation[:, t + 1], achieved[:, t + 1], goal_now, reward[:, t], success[:, t], failed = result
        self.last_failures = []
        if failed.any():
            why = [w for share in self.shares for w in share.failures_of_episode()]
            self.last_failures = [(self.seeds[i], why[i] or "failed") for i in np.flatnonzero(failed)]
        kept = np.flatnonzero(failed == 0)
        episodes = [Episode(observation[i], achieved[i], desired[i], actions[i], reward[i], success[i]) for i in kept]
        return episodes, success[kept, -1].copy()

    def state(self) -> dict[str, object]:
        """Per env (in seed order): RNG state and MuJoCo integration state (call between episodes)."""
        return {"seeded": self.local.seeded, "envs": [state for share in self.shares for state in share.state()]}

    def load_state(self, state: dict[str, Any]) -> None:
        if len(state["envs"]) != len(self.seeds):
            raise ValueError(f"env state for {len(state['envs'])} envs, have {len(self.seeds)}")
        for share, rows in zip(self.shares, self._rows, strict=True):
            share.load_state(state["envs"][rows], bool(state["seeded"]))

    def close(self) -> None:
        for share in self.shares:
            share.close()
