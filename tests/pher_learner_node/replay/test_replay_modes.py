"""Every replay mode: relabel fraction, weights, which priorities get updated."""

from __future__ import annotations

import numpy as np
import pytest

from pher_learner_node.config import ConfigError, RelabelStrategy, ReplayConfig, ReplayMode
from pher_learner_node.episode import EpisodeDims
from pher_learner_node.replay.her import TransitionBatch, make_batch
from pher_learner_node.replay.replay import Replay
from tests.pher_learner_node.helpers import CHI_SQUARE_999, chi_square, synthetic_episode

DIMS = EpisodeDims(observation=4, goal=2, action=3)


def reward_fn(achieved: np.ndarray, desired: np.ndarray, info: object) -> np.ndarray:
    return -(np.linalg.norm(achieved - desired, axis=-1) > 0.05).astype(np.float32)


def make_replay(mode: ReplayMode, seed: int = 0, episodes: int = 20, **options: object) -> Replay:
    rng = np.random.default_rng(seed)
    config = ReplayConfig(mode=mode, capacity_transitions=1000, **options)  # type: ignore[arg-type]
    replay = Replay(config, DIMS, 10, reward_fn, rng)
    for m in range(episodes):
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


def assert_each_tree_is_updated_from_its_rows(replay: Replay, batch: TransitionBatch) -> None:
    """After a priority update, the real tree changed at the real rows' ids, the hindsight tree at the
    hindsight rows' ids, and nowhere else."""
    assert replay.real is not None and replay.hindsight is not None
    real_before = np.array(replay.real.tree.leaves, copy=True)
    her_before = np.array(replay.hindsight.tree.leaves, copy=True)
    replay.update_priorities(batch, np.full(batch.size, 0.25))
    real_changed = set(np.flatnonzero(replay.real.tree.leaves != real_before).tolist())
    her_changed = set(np.flatnonzero(replay.hindsight.tree.leaves != her_before).tolist())
    assert real_changed == set(batch.transition_id[~batch.relabelled].tolist())
    assert her_changed == set(batch.transition_id[batch.relabelled].tolist())


def test_pher_weighted_updates_each_tree_from_its_rows() -> None:
    replay = make_replay(ReplayMode.PHER_WEIGHTED)
    assert replay.real is not None and replay.hindsight is not None
    batch = replay.sample(256, beta=0.4)
    assert_each_tree_is_updated_from_its_rows(replay, batch)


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


FUTURE_ACTUAL_MODES = [m for m in ReplayMode if m.relabels and m is not ReplayMode.PHER_WEIGHTED_PAIRS]


@pytest.mark.parametrize("mode", FUTURE_ACTUAL_MODES)
def test_future_actual_batches_have_the_fractions_goals_and_rewards(mode: ReplayMode) -> None:
    """relabel future_actual 0.3 / 0.45 in every mode that relabels: each row is a future row (goal
    ``ag[e, t']``, t < t' <= T), an actual row (goal ``g[e', 0]`` of another stored episode e' != e,
    e' uniform over the 19 others: chi-square below its 0.1 % point) or a real row, in the
    fractions asked for (each count within 5 binomial standard deviations), the actual rows are
    hindsight rows (``relabelled``), and every reward is the env's compute_reward of the batch."""
    replay = make_replay(mode, relabel=RelabelStrategy.FUTURE_ACTUAL, future_fraction=0.3, actual_fraction=0.45)
    if replay.real is not None:
        replay.real.update_priority(np.arange(200), np.linspace(0.0, 2.0, 200))
    if replay.hindsight is not None:
        replay.hindsight.update_priority(np.arange(200), np.linspace(2.0, 0.0, 200))
    buffer = replay.buffer
    counts = {"future": 0, "actual": 0, "real": 0}
    offsets = np.zeros(19)
    rows = 0
    for _ in range(40):
        batch = replay.sample(256, beta=0.4)
        assert batch.goal_time is not None and batch.goal_episode is not None
        episode, time = buffer.split(batch.transition_id)
        future, actual = batch.goal_time >= 0, batch.goal_episode >= 0
        assert not np.any(future & actual)
        np.testing.assert_array_equal(batch.relabelled, future | actual)
        real = ~batch.relabelled
        counts["future"] += int(future.sum())
        counts["actual"] += int(actual.sum())
        counts["real"] += int(real.sum())
        rows += batch.size
        np.testing.assert_array_equal(batch.desired_goal[real], buffer.desired_goal[episode[real], time[real]])
        later = batch.goal_time[future]
        assert np.all(later > time[future]) and np.all(later <= 10)
        np.testing.assert_array_equal(batch.desired_goal[future], buffer.achieved_goal[episode[future], later])
        other = batch.goal_episode[actual]
        assert np.all(other != episode[actual]) and np.all(other < 20)
        np.testing.assert_array_equal(batch.desired_goal[actual], buffer.desired_goal[other, 0])
        assert not np.any(np.all(batch.desired_goal[actual] == buffer.desired_goal[episode[actual], 0], axis=1))
        offsets += np.bincount((other - episode[actual]) % 20 - 1, minlength=19)
        expected_reward = reward_fn(buffer.achieved_goal[episode, time + 1], batch.desired_goal, {})
        np.testing.assert_array_equal(batch.reward, expected_reward)
        if mode is ReplayMode.PHER:
            np.testing.assert_array_equal(batch.weight[actual], 1.0)
    for kind, p in (("future", 0.3), ("actual", 0.45), ("real", 0.25)):
        tolerance = 5 * np.sqrt(p * (1 - p) / rows)
        assert abs(counts[kind] / rows - p) < tolerance, (kind, counts[kind] / rows, p)
    assert chi_square(offsets, np.full(19, 1 / 19)) < CHI_SQUARE_999[19]


def test_future_actual_rows_are_weighted_and_prioritized_as_hindsight_rows() -> None:
    """pher_weighted with future_actual: the actual rows are drawn from the hindsight tree (their
    weights are its IS weights, some < 1) and their |δ| updates the hindsight tree, never the real one."""
    replay = make_replay(ReplayMode.PHER_WEIGHTED, relabel=RelabelStrategy.FUTURE_ACTUAL)
    assert replay.real is not None and replay.hindsight is not None
    replay.hindsight.update_priority(np.arange(200), np.linspace(3.0, 0.01, 200))
    batch = replay.sample(256, beta=0.6)
    assert batch.goal_episode is not None
    actual = batch.goal_episode >= 0
    assert 60 < actual.sum() < 150  # 0.4 of 256 = 102
    probability = replay.hindsight.probability(batch.transition_id)
    raw = (200 * np.where(batch.relabelled, probability, replay.real.probability(batch.transition_id))) ** -0.6
    np.testing.assert_allclose(batch.weight, raw / raw.max(), rtol=1e-12)
    assert batch.weight[actual].min() < 1.0
    assert_each_tree_is_updated_from_its_rows(replay, batch)


@pytest.mark.parametrize("mode", [ReplayMode.PER, ReplayMode.NONE])
def test_future_actual_leaves_the_modes_without_relabelling_unrelabelled(mode: ReplayMode) -> None:
    replay = make_replay(mode, relabel=RelabelStrategy.FUTURE_ACTUAL)
    batch = replay.sample(256, beta=0.4)
    assert not batch.relabelled.any() and batch.goal_episode is not None and np.all(batch.goal_episode == -1)


def test_with_one_episode_stored_the_actual_rows_take_a_future_goal() -> None:
    replay = make_replay(ReplayMode.UNIFORM, episodes=1, relabel=RelabelStrategy.FUTURE_ACTUAL)
    batch = replay.sample(256, beta=0.4)
    assert batch.goal_time is not None and batch.goal_episode is not None
    assert np.all(batch.goal_episode == -1)
    np.testing.assert_array_equal(batch.relabelled, batch.goal_time >= 0)
    assert 0.7 < batch.relabelled.mean() < 0.9  # future 0.4 + actual 0.4


def test_goal_episode_must_mark_relabelled_rows_of_stored_episodes() -> None:
    replay = make_replay(ReplayMode.UNIFORM)
    rng = np.random.default_rng(0)
    zeros = np.zeros(4, np.int64)
    with pytest.raises(ValueError, match="only on relabelled rows"):
        make_batch(replay.buffer, zeros, zeros, np.zeros(4, bool), np.ones(4), rng, reward_fn, None, zeros + 1)
    with pytest.raises(IndexError, match="20 stored episodes"):
        make_batch(replay.buffer, zeros, zeros, np.ones(4, bool), np.ones(4), rng, reward_fn, None, zeros + 20)


@pytest.mark.parametrize(
    ("options", "field", "message"),
    [
        ({"future_fraction": 0.7, "actual_fraction": 0.4}, "replay.actual_fraction", "must be <= 1"),
        ({"future_fraction": -0.1}, "replay.future_fraction", "finite number in"),
        ({"actual_fraction": 1.5}, "replay.actual_fraction", "finite number in"),
        ({"relabel": "future"}, "replay.relabel", "must be a RelabelStrategy"),
        (
            {"relabel": RelabelStrategy.FUTURE_ACTUAL, "mode": ReplayMode.PHER_WEIGHTED_PAIRS},
            "replay.relabel",
            "not defined for replay.mode pher_weighted_pairs",
        ),
    ],
)
def test_bad_relabel_settings_name_the_field(options: dict[str, object], field: str, message: str) -> None:
    with pytest.raises(ConfigError, match=rf"^{field.replace('.', chr(92) + '.')}: .*{message}"):
        ReplayConfig(**options)  # type: ignore[arg-type]


def test_the_fractions_of_each_strategy() -> None:
    future = ReplayConfig(replay_k=4, future_fraction=0.1, actual_fraction=0.2)
    assert (future.hindsight_p, future.actual_share, future.future_goal_p) == (future.future_p, 0.0, future.future_p)
    actual = ReplayConfig(relabel=RelabelStrategy.FUTURE_ACTUAL, future_fraction=0.4, actual_fraction=0.4)
    assert (actual.hindsight_p, actual.actual_share, actual.future_goal_p) == (0.8, 0.5, 0.4)
    assert (
        ReplayConfig(relabel=RelabelStrategy.FUTURE_ACTUAL, future_fraction=0.0, actual_fraction=0.0).actual_share == 0
    )
