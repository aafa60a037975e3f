"""Episode ring buffer: storage, shape errors, wrap-around (with the samplers' priorities)."""

from __future__ import annotations

import numpy as np
import pytest

from pher_learner_node.config import ReplayConfig, ReplayMode
from pher_learner_node.episode import EpisodeDims
from pher_learner_node.replay.episode_buffer import EpisodeBuffer, EpisodeShapeError
from pher_learner_node.replay.replay import Replay
from tests.pher_learner_node.helpers import synthetic_episode

DIMS = EpisodeDims(observation=4, goal=2, action=3)


def test_capacity_in_transitions_and_storage() -> None:
    buffer = EpisodeBuffer(DIMS, steps=5, capacity_transitions=17)
    assert buffer.capacity_episodes == 3 and buffer.capacity_transitions == 15
    episode = synthetic_episode(DIMS, 5, np.random.default_rng(0), marker=7.0)
    slot = buffer.add(episode)
    assert slot == 0 and buffer.size == 1 and buffer.transitions_stored == 5
    np.testing.assert_allclose(buffer.observation[0], episode.observation, rtol=1e-6)
    np.testing.assert_allclose(buffer.achieved_goal[0], episode.achieved_goal, rtol=1e-6)
    np.testing.assert_array_equal(buffer.transition_ids(2), [10, 11, 12, 13, 14])


def test_rejects_wrong_shapes_with_clear_errors() -> None:
    buffer = EpisodeBuffer(DIMS, steps=5, capacity_transitions=50)
    rng = np.random.default_rng(0)
    with pytest.raises(EpisodeShapeError, match="T=4 transitions, buffer expects 5"):
        buffer.add(synthetic_episode(DIMS, 4, rng))
    with pytest.raises(EpisodeShapeError, match="dims"):
        buffer.add(synthetic_episode(EpisodeDims(4, 2, 2), 5, rng))
    bad = synthetic_episode(DIMS, 5, rng)
    bad.observation[2, 1] = np.nan
    with pytest.raises(EpisodeShapeError, match="observation contains NaN"):
        buffer.add(bad)
    with pytest.raises(ValueError, match="holds no episode"):
        EpisodeBuffer(DIMS, steps=5, capacity_transitions=4)


def test_wrap_around_overwrites_oldest_and_resets_priorities() -> None:
    rng = np.random.default_rng(1)
    replay = Replay(
        ReplayConfig(mode=ReplayMode.PER, capacity_transitions=15), DIMS, 5,
        lambda ag, g, info: -np.ones(len(ag)), rng,
    )  # fmt: skip
    for marker in range(3):
        replay.add_episode(synthetic_episode(DIMS, 5, rng, marker=float(marker)))
    assert replay.real is not None
    replay.real.update_priority(np.arange(15), np.full(15, 0.01))  # low priority everywhere
    replay.real.update_priority(np.array([14]), np.array([3.0]))  # max priority now ~3
    slots = [replay.add_episode(synthetic_episode(DIMS, 5, rng, marker=float(m))) for m in (3, 4)]
    assert slots == [0, 1]
    buffer = replay.buffer
    np.testing.assert_array_equal(buffer.observation[:, 0, 0], [3.0, 4.0, 2.0])
    assert buffer.size == 3 and buffer.next_slot == 2 and buffer.episodes_added == 5
    leaves = replay.real.tree.leaves
    np.testing.assert_allclose(leaves[:10], (3.0 + 1e-6) ** 0.6)  # rewritten slots: max priority
    np.testing.assert_allclose(leaves[10:14], (0.01 + 1e-6) ** 0.6)  # oldest surviving slot untouched
    assert replay.real.population == 15


def test_state_round_trip() -> None:
    rng = np.random.default_rng(2)
    a = EpisodeBuffer(DIMS, 5, 20)
    for m in range(6):
        a.add(synthetic_episode(DIMS, 5, rng, marker=m))
    b = EpisodeBuffer(DIMS, 5, 20)
    b.load_state_dict(a.state_dict())
    assert b.observation.tobytes() == a.observation.tobytes()
    assert (b.size, b.next_slot, b.episodes_added) == (4, 2, 6)
    with pytest.raises(ValueError, match="capacity_episodes"):
        EpisodeBuffer(DIMS, 5, 40).load_state_dict(a.state_dict())


def test_named_arrays_are_columns_of_one_record_per_step() -> None:
    """The record layout: row (e, t) is [o_t | ag_t | g_t | a_t]; the last row of a slot has no goal
    or action (zeros); the named arrays are views that write through."""
    buffer = EpisodeBuffer(DIMS, steps=5, capacity_transitions=15)
    episode = synthetic_episode(DIMS, 5, np.random.default_rng(3))
    buffer.add(episode)
    width = DIMS.observation + 2 * DIMS.goal + DIMS.action
    assert buffer.record.shape == (3, 6, width)
    row = buffer.record[0, 2]
    expected = np.concatenate(
        [episode.observation[2], episode.achieved_goal[2], episode.desired_goal[2], episode.action[2]]
    ).astype(np.float32)
    np.testing.assert_array_equal(row, expected)
    np.testing.assert_array_equal(buffer.record[0, 5, DIMS.observation + DIMS.goal :], 0.0)
    for name in ("observation", "achieved_goal", "desired_goal", "action"):
        assert np.shares_memory(getattr(buffer, name), buffer.record), name


def test_transition_rows_are_the_steps_t_and_t_plus_1() -> None:
    buffer = EpisodeBuffer(DIMS, steps=5, capacity_transitions=15)
    rng = np.random.default_rng(4)
    for marker in (1.0, 2.0, 3.0):
        buffer.add(synthetic_episode(DIMS, 5, rng, marker=marker))
    episode, time = np.array([2, 0, 1, 2]), np.array([4, 0, 3, 0])
    rows = buffer.transition_rows(episode, time)
    assert rows.shape == (4, 2, buffer.columns.width)
    np.testing.assert_array_equal(rows[:, 0], buffer.record[episode, time])
    np.testing.assert_array_equal(rows[:, 1], buffer.record[episode, time + 1])
    np.testing.assert_array_equal(buffer.achieved_goal_rows(episode, time + 1), buffer.achieved_goal[episode, time + 1])


def test_state_dict_keeps_the_per_array_format() -> None:
    """Checkpoints written before the record layout hold four C-contiguous arrays; the layout keeps
    writing (and reading) exactly those, so old checkpoints resume and new ones stay readable."""
    buffer = EpisodeBuffer(DIMS, steps=5, capacity_transitions=15)
    buffer.add(synthetic_episode(DIMS, 5, np.random.default_rng(5)))
    state = buffer.state_dict()
    shapes = {"observation": (1, 6, 4), "achieved_goal": (1, 6, 2), "desired_goal": (1, 5, 2), "action": (1, 5, 3)}
    for name, shape in shapes.items():
        array = state[name]
        assert isinstance(array, np.ndarray) and array.shape == shape and array.flags.c_contiguous, name
    copy = EpisodeBuffer(DIMS, steps=5, capacity_transitions=15)
    copy.load_state_dict(state)
    assert copy.record.tobytes() == buffer.record.tobytes()
