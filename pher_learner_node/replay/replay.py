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
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import numpy.typing as npt

from pher_learner_node.config import ReplayConfig, ReplayMode
from pher_learner_node.episode import Episode, EpisodeDims
from pher_learner_node.replay.episode_buffer import EpisodeBuffer
from pher_learner_node.replay.her import ComputeReward, TransitionBatch, make_batch
from pher_learner_node.replay.prioritized import PrioritizedSampler, UniformSampler

IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]

STATE_VERSION = 1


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
        if self.mode.prioritized:
            self.real = PrioritizedSampler(capacity, config.alpha, config.priority_epsilon, rng)
        else:
            self.uniform = UniformSampler(capacity, rng)
        if self.mode is ReplayMode.PHER_WEIGHTED:
            self.hindsight = PrioritizedSampler(capacity, config.alpha, config.priority_epsilon, rng)

    @property
    def transitions_stored(self) -> int:
        return self.buffer.transitions_stored

    def add_episode(self, episode: Episode) -> int:
        """Store an episode (new transitions get the max priority); returns its slot."""
        slot = self.buffer.add(episode)
        ids = self.buffer.transition_ids(slot)
        for sampler in (self.uniform, self.real, self.hindsight):
            if sampler is not None:
                sampler.mark_new(ids)
        return slot

    def _draw(self, batch_size: int, beta: float) -> tuple[IntArray, FloatArray, npt.NDArray[np.bool_]]:
        """(transition ids, IS weights, relabel mask) for the configured mode."""
        rng, future_p = self._rng, self.config.future_p
        if self.uniform is not None:
            ids, weight = self.uniform.sample(batch_size)
            relabel = rng.random(batch_size) < future_p if self.mode.relabels else np.zeros(batch_size, bool)
            return ids, weight, relabel
        assert self.real is not None
        if self.mode is ReplayMode.PER:
            ids, weight = self.real.sample(batch_size, beta)
            return ids, weight, np.zeros(batch_size, bool)
        if self.mode is ReplayMode.PHER:
            ids, weight = self.real.sample(batch_size, beta)
            relabel = rng.random(batch_size) < future_p
            real = ~relabel
            if real.any():
                weight = weight / weight[real].max()
            return ids, np.where(relabel, 1.0, weight), relabel
        assert self.hindsight is not None
        n_her = int(rng.binomial(batch_size, future_p))
        parts: list[tuple[IntArray, FloatArray]] = []
        for sampler, count in ((self.real, batch_size - n_her), (self.hindsight, n_her)):
            if count > 0:
                part_ids = sampler.tree.sample_stratified(count, rng)
                raw = np.power(sampler.population * sampler.probability(part_ids), -beta)
                parts.append((part_ids, raw))
        ids = np.concatenate([p[0] for p in parts])
        raw_weight = np.concatenate([p[1] for p in parts])
        relabel = np.arange(batch_size) >= batch_size - n_her
        return ids, raw_weight / raw_weight.max(), relabel

    def sample(self, batch_size: int, beta: float) -> TransitionBatch:
        """A relabelled, weighted batch of ``batch_size`` transitions."""
        if self.buffer.size == 0:
            raise ValueError("cannot sample: the replay buffer is empty")
        ids, weight, relabel = self._draw(batch_size, beta)
        episode, time = self.buffer.split(ids)
        b = self.buffer
        return make_batch(
            b.observation, b.achieved_goal, b.desired_goal, b.action,
            episode, time, relabel, weight, self._rng, self.compute_reward,
        )  # fmt: skip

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
        if self.hindsight is not None:
            self.hindsight.update_priority(batch.transition_id[~real], error[~real])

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
