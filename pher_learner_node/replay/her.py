"""Hindsight relabelling, *future* and *actual* goals, as pure functions (OpenAI baselines' her_sampler).

For a sampled transition (episode e, step t) with ``relabel = True`` the goal becomes the goal
achieved at a later step of the same episode,

    t' = t + 1 + floor(U (T - t)),  U ~ U[0, 1)   so  t' ~ U{t+1, ..., T},
    g' = achieved_goal[e, t'],

and every reward (relabelled or not) is recomputed by the environment's own vectorized
``r = compute_reward(achieved_goal[e, t+1], g, info)`` — never reimplemented here. The fraction of
relabelled samples is ``future_p = 1 - 1/(1+k)``; the caller draws the mask, and may give t'
itself (``goal_time``: pher_weighted_pairs draws (t, t') pairs from a priority tree).

With ``replay.relabel = future_actual`` some relabelled rows are *actual* rows instead: their goal is
the desired goal of another stored episode, ``g' = desired_goal[e', 0]`` with
``e' = (e + 1 + floor(U (n - 1))) mod n ~ U({0..n-1} ∖ {e})`` over the n stored episode slots
(:func:`other_episodes`); the caller draws which rows (``goal_episode``).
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
    """True on the hindsight rows: the goal was replaced by a future achieved goal (or, an actual
    row, by another episode's desired goal)."""
    goal_time: IntArray | None = None
    """Step t' of the achieved goal ``achieved_goal[e, t']`` that replaced the goal of each
    future-relabelled row (-1 on the other rows); None where the batch was not built by :func:`make_batch`."""
    goal_episode: IntArray | None = None
    """Episode slot e' whose desired goal ``desired_goal[e', 0]`` replaced the goal of each actual row
    (-1 on the other rows); None where no row is an actual row by construction (relabel future)."""

    @property
    def size(self) -> int:
        return int(self.action.shape[0])


def future_time(time: IntArray, steps: int, rng: np.random.Generator) -> IntArray:
    """``t' ~ U{t+1, ..., T}`` for each t (index into the T+1 achieved goals)."""
    offset = (rng.random(time.shape) * (steps - time)).astype(np.int64)
    return np.asarray(time + 1 + offset, dtype=np.int64)


def other_episodes(episode: IntArray, stored: int, rng: np.random.Generator) -> IntArray:
    """``e' ~ U({0..stored-1} ∖ {e})`` for each e: ``(e + 1 + floor(U (stored - 1))) mod stored``
    (needs ``stored >= 2``)."""
    if stored < 2:
        raise ValueError(f"other episodes need at least 2 stored episodes, got {stored}")
    offset = (rng.random(episode.shape) * (stored - 1)).astype(np.int64)
    return np.asarray((episode + 1 + offset) % stored, dtype=np.int64)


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
    goal_episode: IntArray | None = None,
) -> TransitionBatch:
    """Gather transitions ``(episode, time)`` from the buffer's records, relabel, recompute rewards.

    ``goal_episode`` (-1 or an episode slot e' per row) marks the actual rows, a subset of
    ``relabel``: they get ``desired_goal[e', 0]``. The other relabelled rows (the future rows) get
    their goal steps t' drawn (``t' ~ U{t+1..T}``) unless ``goal_time`` gives them (then the future
    rows must be exactly ``goal_time >= 0``). Each transition's two records (steps t and t+1) come
    from one gather (:meth:`EpisodeBuffer.transition_rows`), a relabelled row's goal from one more;
    every field of the batch is a C-contiguous array of its own.
    """
    steps = buffer.steps
    if episode.shape != time.shape or relabel.shape != time.shape or weight.shape != time.shape:
        raise ValueError("episode, time, relabel and weight must have the same shape")
    if time.size and (time.min() < 0 or time.max() >= steps):
        raise IndexError(f"time index out of [0, {steps})")
    if episode.size and (episode.min() < 0 or episode.max() >= buffer.capacity_episodes):
        raise IndexError(f"episode index out of [0, {buffer.capacity_episodes})")
    future = relabel
    if goal_episode is not None:
        actual = goal_episode >= 0
        if goal_episode.shape != time.shape or np.any(actual & ~relabel):
            raise ValueError("goal_episode must have the batch's shape and be >= 0 only on relabelled rows")
        if np.any(goal_episode >= buffer.size):
            raise IndexError(f"goal_episode out of the {buffer.size} stored episodes")
        future = relabel & ~actual
    if goal_time is None:
        goal_time = draw_goal_time(time, future, steps, rng)
    elif goal_time.shape != time.shape or not np.array_equal(goal_time >= 0, future):
        raise ValueError("goal_time must have the batch's shape and be >= 0 exactly on the future-relabelled rows")
    records = buffer.transition_rows(episode, time)
    current, following = records[:, 0], records[:, 1]
    columns = buffer.columns
    goals = replace_goals(
        np.ascontiguousarray(current[:, columns.desired_goal]), episode, time, goal_time, steps,
        buffer.achieved_goal_rows,
    )  # fmt: skip
    if goal_episode is not None:
        rows = np.flatnonzero(goal_episode >= 0)
        goals[rows] = buffer.desired_goal[goal_episode[rows], 0]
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
        goal_episode=goal_episode,
    )
