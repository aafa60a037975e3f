"""Prioritized sampler: IS weights, max priority, alpha, chi-square, state round trip."""

from __future__ import annotations

import numpy as np
import pytest

from pher_learner_node.replay.prioritized import PrioritizedSampler, UniformSampler, importance_weights
from tests.pher_learner_node.helpers import CHI_SQUARE_999, chi_square


def test_importance_weights_hand_computed() -> None:
    """p^α = [1,2,3,4] → P = [.1,.2,.3,.4], N = 4, β = .5: w_i ∝ (4 P_i)^-½, max-normalized
    → [1, 1/√2, 1/√3, 1/2]."""
    epsilon = 1e-6
    sampler = PrioritizedSampler(4, alpha=0.5, epsilon=epsilon, rng=np.random.default_rng(0))
    ids = np.arange(4)
    sampler.mark_new(ids)
    sampler.update_priority(ids, np.array([1.0, 4.0, 9.0, 16.0]) - epsilon)
    np.testing.assert_allclose(sampler.probability(ids), [0.1, 0.2, 0.3, 0.4])
    indices, weights = sampler.sample(64, beta=0.5)
    assert set(indices.tolist()) == {0, 1, 2, 3}
    expected = {0: 1.0, 1: 1 / np.sqrt(2), 2: 1 / np.sqrt(3), 3: 0.5}
    for index, weight in zip(indices, weights, strict=True):
        assert weight == pytest.approx(expected[int(index)], rel=1e-9)
    np.testing.assert_allclose(importance_weights(np.array([0.1, 0.4]), 4, 1.0), [1.0, 0.25])


def test_new_transitions_get_max_priority() -> None:
    sampler = PrioritizedSampler(10, alpha=0.6, epsilon=1e-6, rng=np.random.default_rng(0))
    sampler.mark_new(np.arange(5))
    np.testing.assert_allclose(sampler.tree.get(np.arange(5)), 1.0)
    sampler.update_priority(np.array([0, 1]), np.array([-5.0, 0.25]))
    assert sampler.max_priority == pytest.approx(5.0 + 1e-6)
    sampler.update_priority(np.array([0]), np.array([0.1]))
    assert sampler.max_priority == pytest.approx(5.0 + 1e-6), "max priority is the max ever assigned"
    sampler.mark_new(np.arange(5, 10))
    np.testing.assert_allclose(sampler.tree.get(np.arange(5, 10)), (5.0 + 1e-6) ** 0.6)
    assert sampler.population == 10


def test_sampling_frequencies_follow_p_alpha() -> None:
    """P(i) = p_i^α / Σ p^α with α = .6; 1e5+ stratified draws, 9 dof, critical value 27.88."""
    rng = np.random.default_rng(2024)
    sampler = PrioritizedSampler(10, alpha=0.6, epsilon=1e-6, rng=rng)
    ids = np.arange(10)
    sampler.mark_new(ids)
    errors = np.linspace(0.1, 3.0, 10)
    sampler.update_priority(ids, errors)
    probabilities = (errors + 1e-6) ** 0.6
    probabilities /= probabilities.sum()
    picks = np.concatenate([sampler.sample(250, beta=0.4)[0] for _ in range(420)])
    counts = np.bincount(picks, minlength=10)
    assert chi_square(counts, probabilities) < CHI_SQUARE_999[9]


def test_update_priority_validation() -> None:
    sampler = PrioritizedSampler(4, alpha=0.6, epsilon=1e-6, rng=np.random.default_rng(0))
    sampler.mark_new(np.arange(4))
    with pytest.raises(ValueError, match="shape"):
        sampler.update_priority(np.arange(2), np.zeros(3))
    with pytest.raises(ValueError, match="NaN"):
        sampler.update_priority(np.arange(2), np.array([np.nan, 1.0]))
    with pytest.raises(ValueError, match="empty"):
        PrioritizedSampler(4, 0.6, 1e-6, np.random.default_rng(0)).sample(2, 0.4)


def test_state_round_trip_continues_identically() -> None:
    a = PrioritizedSampler(100, alpha=0.6, epsilon=1e-6, rng=np.random.default_rng(5))
    a.mark_new(np.arange(60))
    a.update_priority(np.arange(0, 60, 3), np.linspace(0, 2, 20))
    b = PrioritizedSampler(100, alpha=0.6, epsilon=1e-6, rng=np.random.default_rng(5))
    b.load_state_dict(a.state_dict())
    assert b.tree._tree.tobytes() == a.tree._tree.tobytes()
    assert (b.population, b.max_priority) == (a.population, a.max_priority)


def test_uniform_sampler_covers_the_live_prefix() -> None:
    sampler = UniformSampler(100, np.random.default_rng(0))
    sampler.mark_new(np.arange(10, 20))
    sampler.mark_new(np.arange(0, 10))
    indices, weights = sampler.sample(5000)
    assert indices.min() == 0 and indices.max() == 19
    np.testing.assert_array_equal(weights, 1.0)
