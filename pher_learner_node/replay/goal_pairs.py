"""Flat ids of (transition, relabelled goal) pairs, for a priority per pair (pher_weighted_pairs).

An episode slot e holds T transitions; transition t (0..T-1) can be relabelled with the achieved
goal of any step t' in ``t+1..T`` (HER *future*), i.e. ``T - t`` choices, so a slot has
``P = T(T+1)/2`` pairs. Within a slot the pairs are numbered t-major, t' ascending:

    first(t) = Σ_{s<t} (T - s) = t T - t(t-1)/2,
    pair(e, t, t') = e P + first(t) + (t' - t - 1).

Episode slots fill in order (see :mod:`~pher_learner_node.replay.episode_buffer`), so the live pair
ids are a prefix ``0 .. size P - 1``, as the samplers expect. Under HER future a pair is drawn with
probability ``q(e, t, t') = 1 / (N (T - t))`` (a uniform transition, then a uniform later step).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

IntArray = npt.NDArray[np.int64]


class GoalPairs:
    """The pair numbering of episodes of ``steps`` transitions (see the module docstring)."""

    def __init__(self, steps: int) -> None:
        if not isinstance(steps, int) or steps < 1:
            raise ValueError(f"steps must be a positive int, got {steps!r}")
        self.steps = steps
        self.pairs_per_episode = steps * (steps + 1) // 2
        time = np.arange(steps, dtype=np.int64)
        self._first: IntArray = time * steps - time * (time - 1) // 2
        self._time: IntArray = np.repeat(time, steps - time)
        """Step t of each pair of a slot."""
        self._goal_time: IntArray = np.concatenate([np.arange(t + 1, steps + 1, dtype=np.int64) for t in range(steps)])
        """Goal step t' of each pair of a slot."""

    def slot_pair_ids(self, slot: int) -> IntArray:
        """The P pair ids of one episode slot."""
        return slot * self.pairs_per_episode + np.arange(self.pairs_per_episode, dtype=np.int64)

    def pair_id(self, episode: IntArray, time: IntArray, goal_time: IntArray) -> IntArray:
        """``e P + first(t) + (t' - t - 1)``; IndexError unless ``0 <= t < t' <= T``."""
        if time.size and (time.min() < 0 or np.any(goal_time <= time) or goal_time.max() > self.steps):
            raise IndexError(f"pairs need 0 <= t < t' <= {self.steps}")
        return np.asarray(episode * self.pairs_per_episode + self._first[time] + goal_time - time - 1, np.int64)

    def split(self, pair_id: IntArray) -> tuple[IntArray, IntArray, IntArray]:
        """Pair ids → (episode slot, step t, goal step t')."""
        episode, within = np.divmod(pair_id, self.pairs_per_episode)
        return episode.astype(np.int64), self._time[within], self._goal_time[within]
