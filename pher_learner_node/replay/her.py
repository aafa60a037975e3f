"""Hindsight relabelling, *future* strategy, as pure functions (OpenAI baselines' her_sampler).

For a sampled transition (episode e, step t) with ``relabel = True`` the goal becomes the goal
achieved at a later step of the same episode,

    t' = t + 1 + floor(U (T - t)),  U ~ U[0, 1)   so  t' ~ U{t+1, ..., T},
    g' = achieved_goal[e, t'],

and every reward (relabelled or not) is recomputed by the environment's own vectorized
``r = compute_reward(achieved_goal[e, t+1], g, info)`` — never reimplemented here. The fraction of
relabelled samples is ``future_p = 1 - 1/(1+k)``; the caller draws the mask, and may give t'
itself (``goal_time``: pher_weighted_pairs draws (t, t') pairs from a priority tree).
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
    goal_time: IntArray | None = None
    """Step t' of the achieved goal ``achieved_goal[e, t']`` that replaced the goal of each
    relabelled row (-1 on the other rows); None where the batch was not built by :func:`make_batch`."""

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
    goal_time = draw_goal_time(time, relabel, desired_goal.shape[1], rng)
    return goals_at(achieved_goal, desired_goal, episode, time, goal_time)


def draw_goal_time(time: IntArray, relabel: BoolArray, steps: int, rng: np.random.Generator) -> IntArray:
    """``t' ~ U{t+1..T}`` on the relabelled rows, -1 on the others (draws only for the former)."""
    goal_time = np.full(time.shape, -1, dtype=np.int64)
    rows = np.flatnonzero(relabel)
    if rows.size:
        goal_time[rows] = future_time(time[rows], steps, rng)
    return goal_time


def goals_at(
    achieved_goal: FloatArray, desired_goal: FloatArray, episode: IntArray, time: IntArray, goal_time: IntArray
) -> FloatArray:
    """``achieved_goal[e, t']`` where ``goal_time = t' >= 0``, else ``desired_goal[e, t]``."""
    goals = np.array(desired_goal[episode, time], copy=True)
    rows = np.flatnonzero(goal_time >= 0)
    if rows.size:
        later = goal_time[rows]
        if np.any(later <= time[rows]) or later.max() > desired_goal.shape[1]:
            raise IndexError(f"goal_time must lie in t+1..{desired_goal.shape[1]}")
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
    goal_time: IntArray | None = None,
) -> TransitionBatch:
    """Gather transitions ``(episode, time)`` from episode arrays, relabel, recompute rewards.

    The relabelled rows' goal steps t' are drawn (``t' ~ U{t+1..T}``) unless ``goal_time`` gives
    them (then ``relabel`` must be exactly ``goal_time >= 0``).
    """
    steps = action.shape[1]
    if episode.shape != time.shape or relabel.shape != time.shape or weight.shape != time.shape:
        raise ValueError("episode, time, relabel and weight must have the same shape")
    if time.size and (time.min() < 0 or time.max() >= steps):
        raise IndexError(f"time index out of [0, {steps})")
    if goal_time is None:
        goal_time = draw_goal_time(time, relabel, steps, rng)
    elif goal_time.shape != time.shape or not np.array_equal(goal_time >= 0, relabel):
        raise ValueError("goal_time must have the batch's shape and be >= 0 exactly on the relabelled rows")
    goals = goals_at(achieved_goal, desired_goal, episode, time, goal_time)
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
        goal_time=goal_time,
    )
