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

from pher_learner_node.replay.episode_buffer import EpisodeBuffer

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
    return replace_goals(
        np.array(desired_goal[episode, time], copy=True),
        episode, time, goal_time, desired_goal.shape[1],
        lambda rows_episode, later: achieved_goal[rows_episode, later],
    )  # fmt: skip


def replace_goals(
    goals: FloatArray,
    episode: IntArray,
    time: IntArray,
    goal_time: IntArray,
    steps: int,
    achieved_at: Callable[[IntArray, IntArray], FloatArray],
) -> FloatArray:
    """``goals`` (in place) with row b set to ``achieved_at(e_b, t'_b)`` where ``goal_time = t' >= 0``;
    IndexError unless every such ``t'`` lies in ``t+1..T``."""
    rows = np.flatnonzero(goal_time >= 0)
    if rows.size:
        later = goal_time[rows]
        if np.any(later <= time[rows]) or later.max() > steps:
            raise IndexError(f"goal_time must lie in t+1..{steps}")
        goals[rows] = achieved_at(episode[rows], later)
    return goals


def make_batch(
    buffer: EpisodeBuffer,
    episode: IntArray,
    time: IntArray,
    relabel: BoolArray,
    weight: FloatArray,
    rng: np.random.Generator,
    compute_reward: ComputeReward,
    goal_time: IntArray | None = None,
) -> TransitionBatch:
    """Gather transitions ``(episode, time)`` from the buffer's records, relabel, recompute rewards.

    The relabelled rows' goal steps t' are drawn (``t' ~ U{t+1..T}``) unless ``goal_time`` gives
    them (then ``relabel`` must be exactly ``goal_time >= 0``). Each transition's two records
    (steps t and t+1) come from one gather (:meth:`EpisodeBuffer.transition_rows`), a relabelled
    row's goal from one more; every field of the batch is a C-contiguous array of its own.
    """
    steps = buffer.steps
    if episode.shape != time.shape or relabel.shape != time.shape or weight.shape != time.shape:
        raise ValueError("episode, time, relabel and weight must have the same shape")
    if time.size and (time.min() < 0 or time.max() >= steps):
        raise IndexError(f"time index out of [0, {steps})")
    if episode.size and (episode.min() < 0 or episode.max() >= buffer.capacity_episodes):
        raise IndexError(f"episode index out of [0, {buffer.capacity_episodes})")
    if goal_time is None:
        goal_time = draw_goal_time(time, relabel, steps, rng)
    elif goal_time.shape != time.shape or not np.array_equal(goal_time >= 0, relabel):
        raise ValueError("goal_time must have the batch's shape and be >= 0 exactly on the relabelled rows")
    records = buffer.transition_rows(episode, time)
    current, following = records[:, 0], records[:, 1]
    columns = buffer.columns
    goals = replace_goals(
        np.ascontiguousarray(current[:, columns.desired_goal]), episode, time, goal_time, steps,
        buffer.achieved_goal_rows,
    )  # fmt: skip
    next_achieved = np.ascontiguousarray(following[:, columns.achieved_goal])
    reward = np.asarray(compute_reward(next_achieved, goals, {}), dtype=np.float32).reshape(-1)
    if reward.shape != time.shape:
        raise ValueError(f"compute_reward returned shape {reward.shape}, expected {time.shape}")
    return TransitionBatch(
        observation=np.ascontiguousarray(current[:, columns.observation]),
        desired_goal=goals,
        action=np.ascontiguousarray(current[:, columns.action]),
        reward=reward,
        next_observation=np.ascontiguousarray(following[:, columns.observation]),
        weight=weight,
        transition_id=episode * steps + time,
        relabelled=relabel,
        goal_time=goal_time,
    )
