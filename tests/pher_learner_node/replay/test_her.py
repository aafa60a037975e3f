"""Hindsight relabelling with the REAL FetchReach compute_reward."""

from __future__ import annotations

import numpy as np
import pytest

from pher_learner_node.replay.episode_buffer import EpisodeBuffer
from pher_learner_node.replay.her import future_time, make_batch, relabel_goals
from tests.pher_learner_node.helpers import fetch_reach_episodes

Fixture = tuple[EpisodeBuffer, dict[str, np.ndarray], object]


@pytest.fixture(scope="module")
def fetch_reach() -> Fixture:
    """Three real FetchReach episodes in a buffer of three slots, and their arrays as stored (float32)
    plus the env's rewards."""
    episodes, compute_reward, envs = fetch_reach_episodes(3, seed=11)
    envs.close()
    buffer = EpisodeBuffer(episodes[0].dims, 50, 150)
    for episode in episodes:
        buffer.add(episode)
    arrays = {
        name: np.stack([getattr(e, name) for e in episodes]).astype(np.float32)
        for name in ("observation", "achieved_goal", "desired_goal", "action")
    }
    arrays["reward"] = np.stack([e.reward for e in episodes])
    return buffer, arrays, compute_reward


def test_future_time_is_uniform_over_later_steps() -> None:
    rng = np.random.default_rng(0)
    steps = 5
    time = np.repeat(np.arange(steps), 20_000)
    later = future_time(time, steps, rng)
    assert np.all(later > time) and np.all(later <= steps)
    for t in range(steps):
        counts = np.bincount(later[time == t], minlength=steps + 1)[t + 1 :]
        expected = 20_000 / (steps - t)
        assert np.all(np.abs(counts - expected) < 5 * np.sqrt(expected))


def test_unrelabelled_rewards_equal_the_env_rewards(fetch_reach: Fixture) -> None:
    buffer, arrays, compute_reward = fetch_reach
    episode, time = np.repeat(np.arange(3), 50), np.tile(np.arange(50), 3)
    batch = make_batch(
        buffer, episode, time, np.zeros(150, bool), np.ones(150), np.random.default_rng(0), compute_reward,  # type: ignore[arg-type]
    )  # fmt: skip
    np.testing.assert_array_equal(batch.reward, arrays["reward"][episode, time])
    np.testing.assert_array_equal(batch.observation, arrays["observation"][episode, time])
    np.testing.assert_array_equal(batch.action, arrays["action"][episode, time])
    np.testing.assert_array_equal(batch.desired_goal, arrays["desired_goal"][episode, time])
    np.testing.assert_array_equal(batch.next_observation, arrays["observation"][episode, time + 1])
    np.testing.assert_array_equal(batch.transition_id, episode * 50 + time)


def test_batch_fields_are_contiguous_arrays_of_their_own(fetch_reach: Fixture) -> None:
    """The record-layout gather returns every field C-contiguous and not a view of the buffer (what
    torch.from_numpy and the normalizers saw before the layout changed), so writing into a batch
    cannot change the replay."""
    buffer, _, compute_reward = fetch_reach
    rng = np.random.default_rng(2)
    episode, time = rng.integers(0, 3, 64), rng.integers(0, 50, 64)
    batch = make_batch(buffer, episode, time, rng.random(64) < 0.5, np.ones(64), rng, compute_reward)  # type: ignore[arg-type]
    for name in ("observation", "desired_goal", "action", "next_observation", "reward"):
        field = getattr(batch, name)
        assert field.flags.c_contiguous, name
        assert not np.shares_memory(field, buffer.record), name
    before = buffer.record.copy()
    batch.observation[:] = 7.0
    batch.desired_goal[:] = 7.0
    np.testing.assert_array_equal(buffer.record, before)


def test_indices_outside_the_buffer_are_refused(fetch_reach: Fixture) -> None:
    buffer, _, compute_reward = fetch_reach
    rng = np.random.default_rng(0)
    ones, no = np.ones(1), np.zeros(1, bool)
    with pytest.raises(IndexError, match="time"):
        make_batch(buffer, np.array([0]), np.array([50]), no, ones, rng, compute_reward)  # type: ignore[arg-type]
    with pytest.raises(IndexError, match="episode"):
        make_batch(buffer, np.array([3]), np.array([0]), no, ones, rng, compute_reward)  # type: ignore[arg-type]


def test_relabelled_goals_are_future_achieved_goals(fetch_reach: Fixture) -> None:
    buffer, arrays, compute_reward = fetch_reach
    rng = np.random.default_rng(4)
    n = 4000
    episode, time = rng.integers(0, 3, n), rng.integers(0, 50, n)
    relabel = rng.random(n) < 0.8
    batch = make_batch(buffer, episode, time, relabel, np.ones(n), rng, compute_reward)  # type: ignore[arg-type]
    achieved = arrays["achieved_goal"]
    for b in np.flatnonzero(relabel)[:500]:
        future = achieved[episode[b], time[b] + 1 :]
        assert np.any(np.all(future == batch.desired_goal[b], axis=1)), "goal is not a future achieved goal"
    np.testing.assert_array_equal(batch.desired_goal[~relabel], arrays["desired_goal"][episode, time][~relabel])
    # rewards come from the env's own function, row by row
    for b in range(0, n, 97):
        expected = compute_reward(achieved[episode[b], time[b] + 1], batch.desired_goal[b], {})  # type: ignore[operator]
        assert batch.reward[b] == expected
    # the goal achieved right after the action is reached by definition: reward 0
    last = relabel & (time == 49)
    np.testing.assert_array_equal(batch.reward[last], 0.0)
    assert batch.relabelled.tolist() == relabel.tolist()


def test_relabel_goals_draws_nothing_without_relabelling() -> None:
    achieved, desired = np.zeros((1, 3, 2)), np.ones((1, 2, 2))
    rng = np.random.default_rng(0)
    state = rng.bit_generator.state
    relabel_goals(achieved, desired, np.zeros(2, np.int64), np.arange(2), np.zeros(2, bool), rng)
    assert rng.bit_generator.state == state


def test_given_goal_steps_are_used_and_checked(fetch_reach: Fixture) -> None:
    """make_batch(goal_time=...) (pher_weighted_pairs): the relabelled rows take achieved_goal[e, t'] for
    the given t', the env recomputes their rewards, and t' outside t+1..T or off the mask is refused
    (t' = T + 1 would be the next slot's first record in the buffer's layout)."""
    buffer, arrays, compute_reward = fetch_reach
    episode, time = np.array([0, 1, 2, 2]), np.array([0, 10, 49, 3])
    relabel = np.array([True, False, True, True])
    goal_time = np.array([50, -1, 50, 4])
    args = (buffer, episode, time)
    batch = make_batch(*args, relabel, np.ones(4), np.random.default_rng(0), compute_reward, goal_time)  # type: ignore[arg-type]
    achieved = arrays["achieved_goal"]
    np.testing.assert_array_equal(batch.desired_goal[[0, 2, 3]], achieved[[0, 2, 2], [50, 50, 4]])
    np.testing.assert_array_equal(batch.desired_goal[1], arrays["desired_goal"][1, 10])
    np.testing.assert_array_equal(batch.goal_time, goal_time)
    np.testing.assert_array_equal(batch.reward[3], 0.0)  # the goal achieved at t+1 is reached by construction
    with pytest.raises(ValueError, match="goal_time"):
        make_batch(*args, ~relabel, np.ones(4), np.random.default_rng(0), compute_reward, goal_time)  # type: ignore[arg-type]
    with pytest.raises(IndexError, match="goal_time"):
        make_batch(*args, relabel, np.ones(4), np.random.default_rng(0), compute_reward,  # type: ignore[arg-type]
                   np.array([0, -1, 50, 4]))  # fmt: skip
    with pytest.raises(IndexError, match="goal_time"):
        make_batch(*args, relabel, np.ones(4), np.random.default_rng(0), compute_reward,  # type: ignore[arg-type]
                   np.array([51, -1, 50, 4]))  # fmt: skip
