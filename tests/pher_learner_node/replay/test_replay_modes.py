"""Every replay mode: relabel fraction, weights, which priorities get updated."""

from __future__ import annotations

import numpy as np
import pytest

from pher_learner_node.config import ReplayConfig, ReplayMode
from pher_learner_node.episode import EpisodeDims
from pher_learner_node.replay.replay import Replay
from tests.pher_learner_node.helpers import synthetic_episode

DIMS = EpisodeDims(observation=4, goal=2, action=3)


def reward_fn(achieved: np.ndarray, desired: np.ndarray, info: object) -> np.ndarray:
    return -(np.linalg.norm(achieved - desired, axis=-1) > 0.05).astype(np.float32)


def make_replay(mode: ReplayMode, seed: int = 0) -> Replay:
    rng = np.random.default_rng(seed)
    replay = Replay(ReplayConfig(mode=mode, capacity_transitions=1000), DIMS, 10, reward_fn, rng)
    for m in range(20):
        replay.add_episode(synthetic_episode(DIMS, 10, rng, marker=m))
    return replay


@pytest.mark.parametrize("mode", list(ReplayMode))
def test_relabel_fraction_and_weights(mode: ReplayMode) -> None:
    replay = make_replay(mode)
    if mode.prioritized:
        assert replay.real is not None
        replay.real.update_priority(np.arange(200), np.linspace(0.0, 2.0, 200))
    fractions, batch = [], None
    for _ in range(40):
        batch = replay.sample(256, beta=0.4)
        fractions.append(batch.relabelled.mean())
        assert batch.size == 256 and np.all(batch.weight > 0) and np.all(batch.weight <= 1.0)
    assert batch is not None
    expected = 0.8 if mode.relabels else 0.0
    assert abs(np.mean(fractions) - expected) < 0.02
    if mode in (ReplayMode.UNIFORM, ReplayMode.NONE):
        np.testing.assert_array_equal(batch.weight, 1.0)
    if mode is ReplayMode.PHER:
        np.testing.assert_array_equal(batch.weight[batch.relabelled], 1.0)
        assert batch.weight[~batch.relabelled].max() == 1.0 and batch.weight[~batch.relabelled].min() < 1.0
    if mode is ReplayMode.PHER_WEIGHTED:
        assert batch.weight[batch.relabelled].min() < 1.0, "relabelled samples are importance weighted"


def test_pher_updates_only_real_rows() -> None:
    replay = make_replay(ReplayMode.PHER)
    assert replay.real is not None
    batch = replay.sample(256, beta=0.4)
    before = np.array(replay.real.tree.leaves, copy=True)
    replay.update_priorities(batch, np.full(256, 0.5))
    after = replay.real.tree.leaves
    real_ids = set(batch.transition_id[~batch.relabelled].tolist())
    changed = set(np.flatnonzero(after != before).tolist())
    assert changed == real_ids
    np.testing.assert_allclose(after[sorted(real_ids)], (0.5 + 1e-6) ** 0.6)


def test_pher_weighted_updates_each_tree_from_its_rows() -> None:
    replay = make_replay(ReplayMode.PHER_WEIGHTED)
    assert replay.real is not None and replay.hindsight is not None
    batch = replay.sample(256, beta=0.4)
    real_before = np.array(replay.real.tree.leaves, copy=True)
    her_before = np.array(replay.hindsight.tree.leaves, copy=True)
    replay.update_priorities(batch, np.full(256, 0.25))
    real_changed = set(np.flatnonzero(replay.real.tree.leaves != real_before).tolist())
    her_changed = set(np.flatnonzero(replay.hindsight.tree.leaves != her_before).tolist())
    assert real_changed == set(batch.transition_id[~batch.relabelled].tolist())
    assert her_changed == set(batch.transition_id[batch.relabelled].tolist())


def test_per_samples_high_priority_more_often() -> None:
    replay = make_replay(ReplayMode.PER)
    assert replay.real is not None
    errors = np.full(200, 0.01)
    errors[:10] = 10.0
    replay.real.update_priority(np.arange(200), errors)
    ids = np.concatenate([replay.sample(256, 0.4).transition_id for _ in range(20)])
    share = np.mean(ids < 10)
    p = 10 * 10.0**0.6 / (10 * 10.0**0.6 + 190 * 0.01**0.6)
    assert abs(share - p) < 0.02


def test_state_round_trip_samples_identically() -> None:
    a = make_replay(ReplayMode.PHER_WEIGHTED, seed=3)
    a.update_priorities(a.sample(64, 0.4), np.linspace(0, 1, 64))
    rng_b = np.random.default_rng(99)
    b = Replay(ReplayConfig(mode=ReplayMode.PHER_WEIGHTED, capacity_transitions=1000), DIMS, 10, reward_fn, rng_b)
    b.load_state_dict(a.state_dict())
    rng_b.bit_generator.state = a._rng.bit_generator.state
    x, y = a.sample(128, 0.5), b.sample(128, 0.5)
    np.testing.assert_array_equal(x.transition_id, y.transition_id)
    np.testing.assert_array_equal(x.desired_goal, y.desired_goal)
    with pytest.raises(ValueError, match="mode"):
        make_replay(ReplayMode.PER).load_state_dict(a.state_dict())


@pytest.mark.parametrize("mode", [ReplayMode.PER, ReplayMode.PHER, ReplayMode.PHER_WEIGHTED])
def test_weights_equal_the_formula(mode: ReplayMode) -> None:
    """w = (N P_src(i))^-β normalized by the max over the weighted rows (all rows, or the real ones
    in pher where relabelled rows get 1); P_src is the tree each row was drawn from."""
    replay = make_replay(mode, seed=7)
    assert replay.real is not None
    replay.real.update_priority(np.arange(200), np.linspace(0.01, 3.0, 200))
    if replay.hindsight is not None:
        replay.hindsight.update_priority(np.arange(200), np.linspace(3.0, 0.01, 200))
    beta = 0.6
    batch = replay.sample(256, beta)
    ids, relabelled = batch.transition_id, batch.relabelled
    probability = replay.real.probability(ids)
    if replay.hindsight is not None:
        probability = np.where(relabelled, replay.hindsight.probability(ids), probability)
    raw = (200 * probability) ** -beta
    weighted = ~relabelled if mode is ReplayMode.PHER else np.ones_like(relabelled)
    expected = np.where(weighted, raw / raw[weighted].max(), 1.0)
    np.testing.assert_allclose(batch.weight, expected, rtol=1e-12)
