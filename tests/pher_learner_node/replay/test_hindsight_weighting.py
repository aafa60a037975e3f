"""The hindsight-weighting variants (an ablation of PHER) on a hand-computed batch.

Setup shared by every test: 2 episodes of T = 2 steps, so N = 4 transitions (ids 0-3), α = 1 (a
leaf is the priority itself) and β = 1 (``w = 1 / (N P)`` before normalization). The leaves are set
directly, so every probability is an exact fraction:

* real tree ``[1, 1, 1, 13]`` (sum 16): ``N P = [1/4, 1/4, 1/4, 13/4]``, raw w ``[4, 4, 4, 4/13]``;
* hindsight tree ``[4, 2, 1, 1]`` (sum 8): ``N P = [2, 1, 1/2, 1/2]``, raw w ``[1/2, 1, 2, 2]``.

A batch of 400 draws every leaf of both trees (stratified sampling gives each leaf of mass share
>= 2/count at least one draw), so the normalizing maxima are 4 (real) and 2 (hindsight) and every
row's weight is one of the literal values in the tables below.
"""

from __future__ import annotations

import numpy as np
import pytest

from pher_learner_node.config import ReplayConfig, ReplayMode
from pher_learner_node.episode import EpisodeDims
from pher_learner_node.replay.her import TransitionBatch
from pher_learner_node.replay.replay import Replay
from tests.pher_learner_node.helpers import synthetic_episode

DIMS = EpisodeDims(observation=3, goal=2, action=2)
STEPS = 2
BATCH = 400
REAL_LEAVES = [1.0, 1.0, 1.0, 13.0]
HINDSIGHT_LEAVES = [4.0, 2.0, 1.0, 1.0]

EXPECTED = {
    # mode: (weight of real rows by transition id, weight of hindsight rows by transition id)
    ReplayMode.PHER_WEIGHTED: ([1, 1, 1, 1 / 13], [1 / 8, 1 / 4, 1 / 2, 1 / 2]),  # all / 4
    ReplayMode.PHER_WEIGHTED_PER_TREE: ([1, 1, 1, 1 / 13], [1 / 4, 1 / 2, 1, 1]),  # real / 4, hindsight / 2
    ReplayMode.PHER_WEIGHTED_HINDSIGHT_BETA0: ([1, 1, 1, 1 / 13], [1, 1, 1, 1]),  # real / 4, hindsight β = 0
}


def reward_fn(achieved: np.ndarray, desired: np.ndarray, info: object) -> np.ndarray:
    return -(np.linalg.norm(achieved - desired, axis=-1) > 0.05).astype(np.float32)


def hand_replay(mode: ReplayMode, seed: int = 0) -> Replay:
    rng = np.random.default_rng(seed)
    config = ReplayConfig(mode=mode, capacity_transitions=2 * STEPS, alpha=1.0)
    replay = Replay(config, DIMS, STEPS, reward_fn, rng)
    for marker in range(2):
        replay.add_episode(synthetic_episode(DIMS, STEPS, rng, marker=marker))
    assert replay.real is not None and replay.hindsight is not None
    replay.real.tree.update(np.arange(4), REAL_LEAVES)
    return replay


def weights_by_id(ids: np.ndarray, weights: np.ndarray) -> dict[int, float]:
    """The weight of each id, checking that an id always got the same weight."""
    table: dict[int, float] = {}
    for identifier, weight in zip(ids.tolist(), weights.tolist(), strict=True):
        assert table.setdefault(identifier, weight) == pytest.approx(weight, rel=1e-12)
    return table


@pytest.mark.parametrize("mode", list(EXPECTED))
def test_weights_match_the_hand_computed_table(mode: ReplayMode) -> None:
    replay = hand_replay(mode)
    assert replay.hindsight is not None
    replay.hindsight.tree.update(np.arange(4), HINDSIGHT_LEAVES)
    batch = replay.sample(BATCH, beta=1.0)
    real_expected, her_expected = EXPECTED[mode]
    real = weights_by_id(batch.transition_id[~batch.relabelled], batch.weight[~batch.relabelled])
    her = weights_by_id(batch.transition_id[batch.relabelled], batch.weight[batch.relabelled])
    assert sorted(real) == [0, 1, 2, 3] and sorted(her) == [0, 1, 2, 3]
    assert [real[i] for i in range(4)] == pytest.approx(real_expected, rel=1e-12)
    assert [her[i] for i in range(4)] == pytest.approx(her_expected, rel=1e-12)


@pytest.mark.parametrize("mode", [*EXPECTED, ReplayMode.PHER_WEIGHTED_PAIRS])
def test_beta_zero_gives_unit_weights(mode: ReplayMode) -> None:
    """The PHER paper's schedule starts at β0 = 0: the first updates are unweighted in every variant."""
    replay = hand_replay(mode)
    np.testing.assert_array_equal(replay.sample(BATCH, beta=0.0).weight, 1.0)


PAIR_LEAVES = [1.0, 1.0, 2.0, 2.0, 1.0, 1.0]
"""Leaves of the pair tree, ids ``e P + first(t) + t' - t - 1`` with P = 3: (e, t, t') =
(0,0,1) (0,0,2) (0,1,2) (1,0,1) (1,0,2) (1,1,2). Sum 8, so P_her = leaf / 8."""
PAIR_EXPECTED = [1 / 4, 1 / 4, 1 / 4, 1 / 8, 1 / 4, 1 / 2]
"""``w = (N (T - t) P_her)^-1 / 4``: N (T - t) P_her = 4·2/8, 4·2/8, 4·1·2/8, 4·2·2/8, 4·2/8, 4·1/8
= 1, 1, 1, 2, 1, 1/2, divided by the batch max 4 (the real rows' raw 4)."""
PAIRS = [(0, 0, 1), (0, 0, 2), (0, 1, 2), (1, 0, 1), (1, 0, 2), (1, 1, 2)]


def test_pairs_weights_goals_and_priority_updates() -> None:
    replay = hand_replay(ReplayMode.PHER_WEIGHTED_PAIRS)
    assert replay.hindsight is not None and replay.pairs is not None and replay.real is not None
    assert replay.hindsight.capacity == 6 and replay.hindsight.population == 6
    replay.hindsight.tree.update(np.arange(6), PAIR_LEAVES)
    batch = replay.sample(BATCH, beta=1.0)
    assert batch.goal_time is not None
    her = batch.relabelled
    real = weights_by_id(batch.transition_id[~her], batch.weight[~her])
    assert [real[i] for i in range(4)] == pytest.approx(EXPECTED[ReplayMode.PHER_WEIGHTED][0], rel=1e-12)
    np.testing.assert_array_equal(batch.goal_time[~her], -1)
    episode, time = replay.buffer.split(batch.transition_id[her])
    pair_keys = list(zip(episode.tolist(), time.tolist(), batch.goal_time[her].tolist(), strict=True))
    pair_index = [PAIRS.index(key) for key in pair_keys]
    assert sorted(set(pair_index)) == list(range(6))
    by_pair = weights_by_id(np.asarray(pair_index), batch.weight[her])
    assert [by_pair[i] for i in range(6)] == pytest.approx(PAIR_EXPECTED, rel=1e-12)
    # each hindsight row's goal is the achieved goal of its pair's t'
    expected_goal = replay.buffer.achieved_goal[episode, batch.goal_time[her]]
    np.testing.assert_array_equal(batch.desired_goal[her], expected_goal)
    # |δ| of a hindsight row updates its pair's leaf, not the transition's
    error = np.zeros(BATCH)
    rows = np.flatnonzero(her)
    first = rows[[pair_index.index(k) for k in range(6)]]
    error[first] = [10.0, 20.0, 30.0, 40.0, 50.0, 60.0]
    keep = np.zeros(BATCH, bool)
    keep[first] = True
    keep[~her] = True
    sub = _subset(batch, keep)
    replay.update_priorities(sub, error[keep])
    np.testing.assert_allclose(replay.hindsight.tree.leaves, np.array([10, 20, 30, 40, 50, 60]) + 1e-6, rtol=1e-12)


def _subset(batch: TransitionBatch, keep: np.ndarray) -> TransitionBatch:
    """The rows ``keep`` of a batch (so every pair's leaf is written exactly once)."""
    from dataclasses import fields, replace

    present = [f.name for f in fields(batch) if getattr(batch, f.name) is not None]
    return replace(batch, **{name: getattr(batch, name)[keep] for name in present})


def test_pairs_sample_pair_priorities_statistically() -> None:
    """With one pair per transition boosted, that pair (and so its goal step) is drawn at its P_her."""
    rng = np.random.default_rng(1)
    steps = 5
    replay = Replay(ReplayConfig(mode=ReplayMode.PHER_WEIGHTED_PAIRS, capacity_transitions=50, alpha=1.0),
                    DIMS, steps, reward_fn, rng)  # fmt: skip
    for marker in range(10):
        replay.add_episode(synthetic_episode(DIMS, steps, rng, marker=marker))
    assert replay.hindsight is not None and replay.pairs is not None
    leaves = np.ones(10 * 15)
    boosted = replay.pairs.pair_id(np.arange(10), np.zeros(10, np.int64), np.full(10, steps, np.int64))
    leaves[boosted] = 20.0
    replay.hindsight.tree.update(np.arange(150), leaves)
    draws = [replay.sample(512, beta=0.5) for _ in range(20)]
    her_time = np.concatenate([b.transition_id[b.relabelled] % steps for b in draws])
    her_goal = np.concatenate([b.goal_time[b.relabelled] for b in draws if b.goal_time is not None])
    share = np.mean((her_time == 0) & (her_goal == steps))
    expected = 10 * 20.0 / leaves.sum()
    assert abs(share - expected) < 0.02


@pytest.mark.parametrize("mode", [m for m in ReplayMode if m.hindsight_tree])
def test_two_tree_state_round_trip_samples_identically(mode: ReplayMode) -> None:
    a = hand_replay(mode, seed=3)
    a.update_priorities(a.sample(64, 0.4), np.linspace(0, 1, 64))
    rng_b = np.random.default_rng(99)
    b = Replay(a.config, DIMS, STEPS, reward_fn, rng_b)
    b.load_state_dict(a.state_dict())
    rng_b.bit_generator.state = a._rng.bit_generator.state
    x, y = a.sample(128, 0.5), b.sample(128, 0.5)
    np.testing.assert_array_equal(x.transition_id, y.transition_id)
    np.testing.assert_array_equal(x.weight, y.weight)
    np.testing.assert_array_equal(x.desired_goal, y.desired_goal)


def test_mode_properties() -> None:
    two_tree = {m for m in ReplayMode if m.hindsight_tree}
    assert two_tree == {ReplayMode.PHER_WEIGHTED, ReplayMode.PHER_WEIGHTED_PER_TREE,
                        ReplayMode.PHER_WEIGHTED_HINDSIGHT_BETA0, ReplayMode.PHER_WEIGHTED_PAIRS}  # fmt: skip
    assert all(m.relabels and m.prioritized for m in two_tree)
