"""The (transition, goal step) pair numbering of pher_weighted_pairs."""

from __future__ import annotations

import numpy as np
import pytest

from pher_learner_node.replay.goal_pairs import GoalPairs


@pytest.mark.parametrize("steps", [1, 2, 50])
def test_every_pair_has_one_id_in_a_dense_prefix(steps: int) -> None:
    pairs = GoalPairs(steps)
    assert pairs.pairs_per_episode == steps * (steps + 1) // 2
    keys = [(e, t, g) for e in range(3) for t in range(steps) for g in range(t + 1, steps + 1)]
    episode, time, goal = (np.array(column, np.int64) for column in zip(*keys, strict=True))
    ids = pairs.pair_id(episode, time, goal)
    np.testing.assert_array_equal(ids, np.arange(3 * pairs.pairs_per_episode))  # t-major, t' ascending
    back = pairs.split(ids)
    for got, want in zip(back, (episode, time, goal), strict=True):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(pairs.slot_pair_ids(2), ids[2 * pairs.pairs_per_episode :])


def test_hand_computed_ids_for_two_steps() -> None:
    pairs = GoalPairs(2)
    ids = pairs.pair_id(np.array([0, 0, 0, 1, 1, 1]), np.array([0, 0, 1, 0, 0, 1]), np.array([1, 2, 2, 1, 2, 2]))
    np.testing.assert_array_equal(ids, [0, 1, 2, 3, 4, 5])


def test_goal_steps_outside_t_plus_1_to_the_end_are_refused() -> None:
    pairs = GoalPairs(5)
    for time, goal in ((2, 2), (2, 1), (4, 6), (-1, 3)):
        with pytest.raises(IndexError):
            pairs.pair_id(np.array([0]), np.array([time]), np.array([goal]))
    with pytest.raises(ValueError):
        GoalPairs(0)
