"""The evaluation core: Wilson interval values, quotas, and which episodes count (whole ones only)."""

from __future__ import annotations

import math

import pytest

from pher_learner_node.policy.evaluation import EpisodeTally, split_quota, wilson_interval


@pytest.mark.parametrize(
    ("successes", "trials", "low", "high"),
    [(0, 4, 0.0, 0.48990), (4, 4, 0.51010, 1.0), (5, 10, 0.23659, 0.76341), (9, 10, 0.59585, 0.98212),
     (95, 100, 0.88825, 0.97846)],
)  # fmt: skip
def test_wilson_interval_table_values(successes: int, trials: int, low: float, high: float) -> None:
    assert wilson_interval(successes, trials) == (pytest.approx(low, abs=1e-5), pytest.approx(high, abs=1e-5))


def test_wilson_interval_without_trials_is_everything() -> None:
    assert wilson_interval(0, 0) == (0.0, 1.0)


def test_split_quota_spreads_episodes_over_sims() -> None:
    assert split_quota(10, ["a", "b", "c"]) == {"a": 4, "b": 3, "c": 3}
    assert split_quota(1, ["a", "b"]) == {"a": 1, "b": 0}
    with pytest.raises(ValueError, match=">= 1 episode"):
        split_quota(0, ["a"])


def feed(tally: EpisodeTally, sim: str, episode: int, steps: list[int], last: int, success: bool = True) -> None:
    for step in steps:
        tally.add(sim, episode, step, 0.0 if step == 0 else -1.0, step == last, success and step == last)


def test_whole_episodes_count_partial_ones_do_not_and_quotas_hold() -> None:
    tally = EpisodeTally({"a": 2, "b": 1})
    feed(tally, "a", 7, [3, 4, 5], last=5)  # seen from its middle: not counted, not even as open
    feed(tally, "a", 8, [0, 0, 1, 1, 2, 3], last=3)  # republished records are ignored
    feed(tally, "b", 0, [0, 1, 3], last=3)  # a gap: skipped
    assert [r.episode for r in tally.results] == [8] and tally.skipped == 1
    assert not tally.complete
    feed(tally, "b", 1, [0, 1, 2], last=2, success=False)
    feed(tally, "a", 9, [0, 1, 2, 3, 4], last=4)
    feed(tally, "a", 10, [0, 1], last=1)  # over quota: ignored
    assert tally.complete
    summary = tally.summary()
    assert summary["episodes"] == 3 and summary["successes"] == 2
    assert summary["success_rate"] == pytest.approx(2 / 3)
    assert summary["mean_return"] == pytest.approx(-(3 + 4 + 2) / 3)
    assert summary["mean_episode_length"] == pytest.approx(3.0)
    assert [(e["sim_id"], e["episode"]) for e in summary["per_episode"]] == [("a", 8), ("a", 9), ("b", 1)]


def test_an_episode_that_never_closed_is_skipped_when_the_next_begins() -> None:
    tally = EpisodeTally({"a": 1})
    feed(tally, "a", 0, [0, 1, 2], last=99)
    feed(tally, "a", 1, [0, 1], last=1)
    assert tally.skipped == 1 and [r.episode for r in tally.results] == [1]
    assert math.isnan(EpisodeTally({"a": 1}).summary()["success_rate"])


def test_wilson_interval_contains_the_rate_exactly_at_the_ends() -> None:
    """For n/n the upper bound is exactly 1.0 and for 0/n the lower bound exactly 0.0 (not 0.9999999999999999)."""
    for trials in range(1, 60):
        assert wilson_interval(trials, trials)[1] == 1.0 and wilson_interval(0, trials)[0] == 0.0
