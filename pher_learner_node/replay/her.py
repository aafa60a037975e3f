"""Hindsight relabelling, *future* strategy, as pure functions (OpenAI baselines' her_sampler).

For a sampled transition (episode e, step t) with ``relabel = True`` the goal becomes the goal
achieved at a later step of the same episode,

    t' = t + 1 + floor(U (T - t)),  U ~ U[0, 1)   so  t' ~ U{t+1, ..., T},
    g' = achieved_goal[e, t'],

and every reward (relabelled or not) is recomputed by the environment's own vectorized
``r = compute_reward(achieved_goal[e, t+1], g, info)`` — never reimplemented here. The fraction of
relabelled samples is ``future_p = 1 - 1/(1+k)``; the caller draws the mask.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.floating[Any]]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
ComputeReward = Callable[[Any, Any, Any], Any]
"""``compute_reward(achieved_goal[B, g], desired_goal[B, g], info) -> reward[B]``, e.g.
``env.unwrapped.compute_reward``."""


@dataclass(frozen=True, eq=False)
class TransitionBatch:
    """A training batch; row b is transition ``(episode[b], time[b])`` with goal ``desired_goal[b]``."""

    observation: FloatArray
    desired_goal: FloatArray
    action: FloatArray
    reward: FloatArray
    next_observation: FloatArray
    weight: FloatArray
    """Importance-sampling weight of each sample (1 where not prioritized)."""
    transition_id: IntArray
    """Flat buffer id ``episode T + time`` of each sample (for priority updates)."""
    relabelled: BoolArray
    """True where the goal was replaced by a future achieved goal."""

    @property
    def size(self) -> int:
        return int(self.action.shape[0])


def future_time(time: IntArray, steps: int, rng: np.random.Generator) -> IntArray:
    """``t' ~ U{t+1, ..., T}`` for each t (index into the T+1 achieved goals)."""
    offset = (rng.random(time.shape) * (steps - time)).astype(np.int64)
    return np.asarray(time + 1 + offset, dtype=np.int64)


def relabel_goals(
    achieved_goal: FloatArray,
    desired_goal: FloatArray,
    episode: IntArray,
    time: IntArray,
    relabel: BoolArray,
    rng: np.random.Generator,
) -> FloatArray:
    """Goals of the batch: ``desired_goal[e, t]`` or, where ``relabel``, ``achieved_goal[e, t']``.

    ``achieved_goal`` is ``[E, T+1, g]`` and ``desired_goal`` ``[E, T, g]`` (the buffer's arrays).
    Draws from ``rng`` only for the relabelled rows.
    """
    steps = desired_goal.shape[1]
    goals = np.array(desired_goal[episode, time], copy=True)
    rows = np.flatnonzero(relabel)
    if rows.size:
        later = future_time(time[rows], steps, rng)
        goals[rows] = achieved_goal[episode[rows], later]
    return goals


def make_batch(
    observation: FloatArray,
    achieved_goal: FloatArray,
    desired_goal: FloatArray,
    action: FloatArray,
    episode: IntArray,
    time: IntArray,
    relabel: BoolArray,
    weight: FloatArray,
    rng: np.random.Generator,
    compute_reward: ComputeReward,
) -> TransitionBatch:
    """Gather transitions ``(episode, time)`` from episode arrays, relabel, recompute rewards."""
    steps = action.shape[1]
    if episode.shape != time.shape or relabel.shape != time.shape or weight.shape != time.shape:
        raise ValueError("episode, time, relabel and weight must have the same shape")
    if time.size and (time.min() < 0 or time.max() >= steps):
        raise IndexError(f"time index out of [0, {steps})")
    goals = relabel_goals(achieved_goal, desired_goal, episode, time, relabel, rng)
    next_achieved = achieved_goal[episode, time + 1]
    reward = np.asarray(compute_reward(next_achieved, goals, {}), dtype=np.float32).reshape(-1)
    if reward.shape != time.shape:
        raise ValueError(f"compute_reward returned shape {reward.shape}, expected {time.shape}")
    return TransitionBatch(
        observation=observation[episode, time],
        desired_goal=goals,
        action=action[episode, time],
        reward=reward,
        next_observation=observation[episode, time + 1],
        weight=weight,
        transition_id=episode * steps + time,
        relabelled=relabel,
    )
