"""Samplers over flat transition ids, with TorchRL's small contract.

``sample(batch_size) -> (indices, weights)`` and ``update_priority(indices, td_error)``;
``mark_new(indices)`` registers freshly written transitions (overwritten ones included). Live ids
are always a prefix ``0 .. population-1`` (the episode ring fills slots in order), so the
population is ``max(id) + 1`` over all marked ids.

Prioritized (Schaul et al. 2016, proportional variant):

    p_i = |δ_i| + ε,   P(i) = p_i^α / Σ_j p_j^α,   w_i = (N P(i))^-β / max_{b in batch} w_b

with N the number of live transitions. New transitions get ``p_max^α`` where ``p_max`` is the
largest priority ever assigned (initially 1), so each is replayed at least about once. The weights
are normalized by the batch maximum (so w <= 1; only the relative scale matters for the loss).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import numpy.typing as npt

from pher_learner_node.replay.sum_tree import SumTree

IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]


def importance_weights(probability: FloatArray, population: int, beta: float) -> FloatArray:
    """``w = (N P)^-β / max w`` for the sampled probabilities ``P`` (all > 0)."""
    if population < 1:
        raise ValueError(f"population must be >= 1, got {population}")
    if probability.size and probability.min() <= 0.0:
        raise ValueError("sampled probabilities must be > 0")
    weights = np.power(population * probability, -beta)
    return np.asarray(weights / weights.max(), dtype=np.float64)


class UniformSampler:
    """``i ~ U{0..N-1}`` over the live ids (a prefix, as the episode ring keeps them); w = 1."""

    def __init__(self, capacity: int, rng: np.random.Generator) -> None:
        self.capacity = capacity
        self._rng = rng
        self.population = 0

    def mark_new(self, indices: IntArray) -> None:
        if indices.size:
            self.population = max(self.population, int(indices.max()) + 1)

    def sample(self, batch_size: int, beta: float = 1.0) -> tuple[IntArray, FloatArray]:
        del beta
        if self.population == 0:
            raise ValueError("cannot sample from an empty buffer")
        indices = self._rng.integers(0, self.population, size=batch_size, dtype=np.int64)
        return indices, np.ones(batch_size, dtype=np.float64)

    def update_priority(self, indices: IntArray, td_error: npt.ArrayLike) -> None:
        del indices, td_error

    def state_dict(self) -> dict[str, object]:
        return {"population": self.population}

    def load_state_dict(self, state: Mapping[str, object]) -> None:
        self.population = int(state["population"])  # type: ignore[call-overload]


class PrioritizedSampler:
    """Proportional prioritized sampling with a :class:`SumTree` of ``p^α`` (see module docstring)."""

    def __init__(self, capacity: int, alpha: float, epsilon: float, rng: np.random.Generator) -> None:
        if alpha < 0:
            raise ValueError(f"alpha must be >= 0, got {alpha}")
        if epsilon <= 0:
            raise ValueError(f"epsilon must be > 0, got {epsilon}")
        self.capacity = capacity
        self.alpha = alpha
        self.epsilon = epsilon
        self._rng = rng
        self.tree = SumTree(capacity)
        self.population = 0
        self.max_priority = 1.0
        """Largest priority p (not p^α) ever assigned; new transitions get it."""

    def mark_new(self, indices: IntArray) -> None:
        if indices.size:
            self.population = max(self.population, int(indices.max()) + 1)
        self.tree.update(indices, self.max_priority**self.alpha)

    def probability(self, indices: IntArray) -> FloatArray:
        """``P(i) = p_i^α / Σ p^α``."""
        return self.tree.get(indices) / self.tree.total

    def sample(self, batch_size: int, beta: float) -> tuple[IntArray, FloatArray]:
        """Stratified proportional draw; weights ``(N P(i))^-β`` normalized by the batch maximum."""
        if self.population == 0:
            raise ValueError("cannot sample from an empty buffer")
        indices = self.tree.sample_stratified(batch_size, self._rng)
        return indices, importance_weights(self.probability(indices), self.population, beta)

    def update_priority(self, indices: IntArray, td_error: npt.ArrayLike) -> None:
        """``p_i ← |δ_i| + ε`` (and track the max priority)."""
        error = np.abs(np.asarray(td_error, dtype=np.float64)).reshape(-1)
        if error.shape != indices.shape:
            raise ValueError(f"td_error shape {error.shape} does not match indices {indices.shape}")
        if not np.all(np.isfinite(error)):
            raise ValueError("td_error contains NaN or inf")
        if error.size == 0:
            return
        priority = error + self.epsilon
        self.max_priority = max(self.max_priority, float(priority.max()))
        self.tree.update(indices, np.power(priority, self.alpha))

    def state_dict(self) -> dict[str, object]:
        """The live leaves only: the tree is rebuilt bit-identically from them (see SumTree)."""
        return {
            "population": self.population,
            "max_priority": self.max_priority,
            "leaves": np.array(self.tree.leaves[: self.population], copy=True),
        }

    def load_state_dict(self, state: Mapping[str, object]) -> None:
        population = int(state["population"])  # type: ignore[call-overload]
        live = np.asarray(state["leaves"], dtype=np.float64)
        if live.shape != (population,) or population > self.capacity:
            raise ValueError(f"sampler state has {live.shape} leaves for population {population}")
        leaves = np.zeros(self.capacity, dtype=np.float64)
        leaves[:population] = live
        self.tree.rebuild(leaves)
        self.population = population
        self.max_priority = float(state["max_priority"])  # type: ignore[arg-type]
