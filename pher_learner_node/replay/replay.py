"""The replay of one :class:`ReplayMode`: episode ring + sampler(s) + hindsight relabelling.

``sample(B, β)`` returns a :class:`TransitionBatch` whose rewards come from the env's
``compute_reward``; ``update_priorities(batch, δ)`` feeds the TD errors back. Per mode
(equations in :class:`pher_learner_node.config.ReplayMode`):

* uniform: ids uniform, relabel ~ Bernoulli(future_p), w = 1, no priorities.
* none: ids uniform, no relabel, w = 1.
* per: ids ~ P, no relabel, w = (N P)^-β / max w, all B TD errors update priorities.
* pher: ids ~ P, relabel ~ Bernoulli(future_p); real rows w = (N P)^-β / max over the real rows,
  relabelled rows w = 1; only real rows update priorities.
* pher_weighted: n_her ~ Binomial(B, future_p) ids from the hindsight tree (then relabelled),
  B - n_her ids from the real tree; w = (N P_src)^-β / max over the whole batch; each row's |δ|
  updates its own tree.
* pher_weighted_per_tree: as pher_weighted, but each tree's rows are normalized by their own max.
* pher_weighted_hindsight_beta0: as pher_weighted_per_tree with β = 0 for the hindsight rows (w = 1).
* pher_weighted_pairs: the hindsight tree has a leaf per (transition, goal step) pair
  (:mod:`~pher_learner_node.replay.goal_pairs`); hindsight rows are drawn as pairs, their goal is
  the pair's, w = (N (T - t) P_her)^-β; real rows as in pher_weighted; max over the whole batch.

"future_p" above is ``config.hindsight_p``: future_p under ``replay.relabel = future``,
``future_fraction + actual_fraction`` under future_actual, where each hindsight row is then an
actual row (another stored episode's desired goal) with probability ``actual_share`` and a future
row otherwise (:class:`~pher_learner_node.config.RelabelStrategy`). Actual rows are hindsight rows
in every respect: weights, trees and priority updates as the future rows'.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import numpy.typing as npt

from pher_learner_node.config import RelabelStrategy, ReplayConfig, ReplayMode
from pher_learner_node.episode import Episode, EpisodeDims
from pher_learner_node.replay.episode_buffer import EpisodeBuffer
from pher_learner_node.replay.goal_pairs import GoalPairs
from pher_learner_node.replay.her import ComputeReward, TransitionBatch, make_batch, other_episodes
from pher_learner_node.replay.prioritized import PrioritizedSampler, UniformSampler

IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]

STATE_VERSION = 1

_PER_TREE_NORMALIZATION = (ReplayMode.PHER_WEIGHTED_PER_TREE, ReplayMode.PHER_WEIGHTED_HINDSIGHT_BETA0)
"""Two-tree modes whose rows are normalized by their own tree's max (else by the batch max)."""


class Replay:
    """Replay buffer + sampling of one mode."""

    def __init__(
        self,
        config: ReplayConfig,
        dims: EpisodeDims,
        steps: int,
        compute_reward: ComputeReward,
        rng: np.random.Generator,
    ) -> None:
        self.config = config
        self.mode = config.mode
        self.compute_reward = compute_reward
        self._rng = rng
        self.buffer = EpisodeBuffer(dims, steps, config.capacity_transitions)
        capacity = self.buffer.capacity_transitions
        self.uniform: UniformSampler | None = None
        self.real: PrioritizedSampler | None = None
        self.hindsight: PrioritizedSampler | None = None
        self.pairs: GoalPairs | None = None
        """The pair numbering of the hindsight tree (pher_weighted_pairs only)."""
        if self.mode.prioritized:
            self.real = PrioritizedSampler(capacity, config.alpha, config.priority_epsilon, rng)
        else:
            self.uniform = UniformSampler(capacity, rng)
        if self.mode is ReplayMode.PHER_WEIGHTED_PAIRS:
            self.pairs = GoalPairs(steps)
            pair_capacity = self.buffer.capacity_episodes * self.pairs.pairs_per_episode
            self.hindsight = PrioritizedSampler(pair_capacity, config.alpha, config.priority_epsilon, rng)
        elif self.mode.hindsight_tree:
            self.hindsight = PrioritizedSampler(capacity, config.alpha, config.priority_epsilon, rng)

    @property
    def transitions_stored(self) -> int:
        return self.buffer.transitions_stored

    def add_episode(self, episode: Episode) -> int:
        """Store an episode (new transitions get the max priority); returns its slot."""
        slot = self.buffer.add(episode)
        ids = self.buffer.transition_ids(slot)
        for sampler in (self.uniform, self.real):
            if sampler is not None:
                sampler.mark_new(ids)
        if self.hindsight is not None:
            self.hindsight.mark_new(self.pairs.slot_pair_ids(slot) if self.pairs is not None else ids)
        return slot

    def _draw(self, batch_size: int, beta: float) -> tuple[IntArray, FloatArray, npt.NDArray[np.bool_]]:
        """(transition ids, IS weights, relabel mask) for the one-tree modes."""
        rng, future_p = self._rng, self.config.hindsight_p
        if self.uniform is not None:
            ids, weight = self.uniform.sample(batch_size)
            relabel = rng.random(batch_size) < future_p if self.mode.relabels else np.zeros(batch_size, bool)
            return ids, weight, relabel
        assert self.real is not None
        if self.mode is ReplayMode.PER:
            ids, weight = self.real.sample(batch_size, beta)
            return ids, weight, np.zeros(batch_size, bool)
        ids, weight = self.real.sample(batch_size, beta)
        relabel = rng.random(batch_size) < future_p
        real = ~relabel
        if real.any():
            weight = weight / weight[real].max()
        return ids, np.where(relabel, 1.0, weight), relabel

    def _draw_two_trees(
        self, batch_size: int, beta: float
    ) -> tuple[IntArray, FloatArray, npt.NDArray[np.bool_], IntArray | None]:
        """(transition ids, IS weights, relabel mask, goal steps t' (-1 on real rows) or None to draw
        them) for the pher_weighted* modes: the ``B - n_her`` real rows first, then the ``n_her``
        hindsight rows (module docstring)."""
        assert self.real is not None and self.hindsight is not None
        rng = self._rng
        n_her = int(rng.binomial(batch_size, self.config.hindsight_p))
        n_real = batch_size - n_her
        real_ids = self.real.tree.sample_stratified(n_real, rng) if n_real > 0 else np.zeros(0, np.int64)
        real_raw = np.power(self.real.population * self.real.probability(real_ids), -beta)
        her_draw = self.hindsight.tree.sample_stratified(n_her, rng) if n_her > 0 else np.zeros(0, np.int64)
        her_probability = self.hindsight.probability(her_draw)
        goal_time = np.full(batch_size, -1, dtype=np.int64)
        if self.pairs is not None:
            episode, time, goal_time[n_real:] = self.pairs.split(her_draw)
            her_ids = episode * self.buffer.steps + time
            target = self.real.population * (self.buffer.steps - time)
            her_raw = np.power(target * her_probability, -beta)
        else:
            her_ids = her_draw
            her_beta = 0.0 if self.mode is ReplayMode.PHER_WEIGHTED_HINDSIGHT_BETA0 else beta
            her_raw = np.power(self.hindsight.population * her_probability, -her_beta)
        if self.mode in _PER_TREE_NORMALIZATION:
            weight = np.concatenate([_normalized(real_raw), _normalized(her_raw)])
        else:
            weight = _normalized(np.concatenate([real_raw, her_raw]))
        relabel = np.arange(batch_size) >= n_real
        return np.concatenate([real_ids, her_ids]), weight, relabel, goal_time if self.pairs is not None else None

    def sample(self, batch_size: int, beta: float) -> TransitionBatch:
        """A relabelled, weighted batch of ``batch_size`` transitions."""
        if self.buffer.size == 0:
            raise ValueError("cannot sample: the replay buffer is empty")
        goal_time: IntArray | None = None
        if self.hindsight is not None:
            ids, weight, relabel, goal_time = self._draw_two_trees(batch_size, beta)
        else:
            ids, weight, relabel = self._draw(batch_size, beta)
        episode, time = self.buffer.split(ids)
        goal_episode = self._actual_goal_episodes(episode, relabel)
        return make_batch(
            self.buffer, episode, time, relabel, weight, self._rng, self.compute_reward, goal_time, goal_episode
        )

    def _actual_goal_episodes(self, episode: IntArray, relabel: npt.NDArray[np.bool_]) -> IntArray | None:
        """relabel future_actual: for each hindsight row, with probability ``actual_share``, another
        stored episode slot e' whose desired goal it gets (-1 on the other rows); None under relabel
        future (no draw, so its batches are those of before the option). With one episode stored,
        no row is an actual row."""
        if self.config.relabel is not RelabelStrategy.FUTURE_ACTUAL:
            return None
        goal_episode = np.full(episode.shape, -1, dtype=np.int64)
        hindsight = np.flatnonzero(relabel)
        actual = hindsight[self._rng.random(hindsight.size) < self.config.actual_share]
        if actual.size and self.buffer.size >= 2:
            goal_episode[actual] = other_episodes(episode[actual], self.buffer.size, self._rng)
        return goal_episode

    def update_priorities(self, batch: TransitionBatch, td_error: npt.ArrayLike) -> None:
        """Feed |δ| back to the tree(s) the rows came from (see module docstring)."""
        if self.real is None:
            return
        error = np.asarray(td_error, dtype=np.float64).reshape(-1)
        if error.shape != (batch.size,):
            raise ValueError(f"td_error has shape {error.shape}, batch has {batch.size} rows")
        if self.mode is ReplayMode.PER:
            self.real.update_priority(batch.transition_id, error)
            return
        real = ~batch.relabelled
        self.real.update_priority(batch.transition_id[real], error[real])
        if self.hindsight is None:
            return
        her_ids = batch.transition_id[~real]
        if self.pairs is not None:
            if batch.goal_time is None:
                raise ValueError("pher_weighted_pairs needs the batch's goal_time to update pair priorities")
            episode, time = self.buffer.split(her_ids)
            her_ids = self.pairs.pair_id(episode, time, batch.goal_time[~real])
        self.hindsight.update_priority(her_ids, error[~real])

    def state_dict(self) -> dict[str, object]:
        state: dict[str, object] = {"version": STATE_VERSION, "mode": self.mode.value}
        state["buffer"] = self.buffer.state_dict()
        for name in ("uniform", "real", "hindsight"):
            sampler = getattr(self, name)
            if sampler is not None:
                state[name] = sampler.state_dict()
        return state

    def load_state_dict(self, state: Mapping[str, object]) -> None:
        if state.get("version") != STATE_VERSION:
            raise ValueError(f"replay state version {state.get('version')!r}, expected {STATE_VERSION}")
        if state.get("mode") != self.mode.value:
            raise ValueError(f"replay state is for mode {state.get('mode')!r}, this replay is {self.mode.value!r}")
        self.buffer.load_state_dict(state["buffer"])  # type: ignore[arg-type]
        for name in ("uniform", "real", "hindsight"):
            sampler = getattr(self, name)
            if sampler is not None:
                sampler.load_state_dict(state[name])


def _normalized(raw: FloatArray) -> FloatArray:
    """``raw / max raw`` (unchanged when empty)."""
    return raw / raw.max() if raw.size else raw
