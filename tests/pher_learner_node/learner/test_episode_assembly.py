"""Table tests of episode assembly: every rule of pher_learner_node.learner.episode_assembly, without DDS."""

from __future__ import annotations

import numpy as np
import pytest

from pher_learner_node.learner.episode_assembly import DropReason, EpisodeAssembler, episode_from_records
from pher_msgs_py import StepRecord

T = 3


def record(
    episode: int, step: int, *, done: bool | None = None, observation_size: int = 4, salt: float = 0.0
) -> StepRecord:
    closes = step == T if done is None else done
    base = episode * 100.0 + step + salt
    return StepRecord(
        episode=episode,
        step=step,
        observation=np.full(observation_size, base),
        achieved_goal=np.full(2, base + 0.5),
        desired_goal=np.full(2, episode + 0.25),
        action=np.zeros(2) if step == 0 else np.full(2, base / 1000.0),
        reward=0.0 if step == 0 else -1.0,
        terminated=False,
        truncated=closes,
        is_success=step == T,
    )


def full(episode: int) -> list[StepRecord]:
    return [record(episode, k) for k in range(T + 1)]


def feed(assembler: EpisodeAssembler, records: list[StepRecord], sim: str = "sim_0") -> list[int]:
    return [done.episode_id for r in records if (done := assembler.add(sim, r)) is not None]


def test_episode_shapes_and_alignment() -> None:
    """Transition t pairs state t with action/reward/success carried by record t+1."""
    records = full(4)
    episode = episode_from_records(records)
    assert episode.steps == T
    assert episode.observation.shape == (T + 1, 4)
    assert episode.desired_goal.shape == (T, 2)
    np.testing.assert_array_equal(episode.action[0], records[1].action)
    np.testing.assert_array_equal(episode.reward, [-1.0] * T)
    np.testing.assert_array_equal(episode.is_success, [0.0, 0.0, 1.0])
    np.testing.assert_array_equal(episode.achieved_goal[-1], records[-1].achieved_goal)


CASES = [
    # name, records, stored episode ids, the drop reason counted (or None)
    ("complete", full(0), [0], None),
    ("two in a row", full(0) + full(1), [0, 1], None),
    ("cut short by a new episode", full(0)[:2] + full(1), [1], DropReason.INCOMPLETE),
    ("gap", [full(0)[i] for i in (0, 1, 3)], [], DropReason.OUT_OF_ORDER),
    ("backwards", [full(0)[i] for i in (0, 1, 2, 1, 3)], [], DropReason.OUT_OF_ORDER),
    ("other episode id mid-episode", full(0)[:2] + [record(5, 2), record(5, 3)], [], DropReason.OUT_OF_ORDER),
    ("conflicting duplicate", full(0)[:2] + [record(0, 1, salt=0.5)] + full(0)[2:], [], DropReason.DUPLICATE),
    ("whole episode twice", full(0) + full(0), [0], DropReason.DUPLICATE),
    ("closed too early", [record(0, 0), record(0, 1, done=True)], [], DropReason.INCOMPLETE),
    ("sizes change", full(0)[:2] + [record(0, 2, observation_size=5), record(0, 3)], [], DropReason.MALFORMED),
    ("tail of an episode we never saw start", full(0)[2:] + full(1), [1], None),
]


@pytest.mark.parametrize(("name", "records", "stored", "reason"), CASES, ids=[c[0] for c in CASES])
def test_assembly_table(name: str, records: list[StepRecord], stored: list[int], reason: DropReason | None) -> None:
    assembler = EpisodeAssembler(expected_steps=T)
    assert feed(assembler, records) == stored
    expected = dict.fromkeys(DropReason, 0)
    if reason is not None:
        expected[reason] = 1
    assert assembler.counters.dropped == expected
    assert assembler.counters.stored == len(stored)


def test_identical_republish_is_ignored_not_dropped() -> None:
    """The lockstep sim republishes step k on a timeout; that must not cost the episode."""
    records = full(0)
    assembler = EpisodeAssembler(expected_steps=T)
    assert feed(assembler, [records[0], records[1], records[1], records[1], records[2], records[3]]) == [0]
    assert assembler.counters.republished_ignored == 2
    assert assembler.counters.dropped_total == 0


def test_republished_step_zero_is_ignored_not_a_restart() -> None:
    """A lockstep republish of step 0 (identical bytes, sent when the first command times out) is counted as
    republished, not taken for a new episode start that would drop the open episode as INCOMPLETE."""
    records = full(0)
    assembler = EpisodeAssembler(expected_steps=T)
    assert feed(assembler, [records[0], records[0], *records[1:]]) == [0]
    assert assembler.counters.republished_ignored == 1
    assert assembler.counters.dropped_total == 0


def test_interleaved_sims_are_independent() -> None:
    assembler = EpisodeAssembler(expected_steps=T)
    a, b = full(0), full(0)
    out = []
    for ra, rb in zip(a, b, strict=True):
        out += feed(assembler, [ra], "sim_a") + feed(assembler, [rb], "sim_b")
    assert out == [0, 0]
    assert assembler.counters.stored == 2


def test_restarted_sim_may_reuse_ids_and_its_cut_episode_is_dropped_by_the_next_start() -> None:
    assembler = EpisodeAssembler(expected_steps=T)
    feed(assembler, full(0) + full(1)[:2])
    assembler.restart_sim("sim_0")  # respawned: episode 1 was cut by the crash
    assert feed(assembler, full(0)) == [0]  # numbering from 0 again is no duplicate
    assert assembler.counters.dropped[DropReason.INCOMPLETE] == 1


def test_restart_keeps_an_episode_whose_records_overtook_the_spec() -> None:
    """A changed spec (a re-seed by ``RosGoalEnv.reset(seed=...)``) announced after the new episode's first
    records keeps that episode: the restart drops nothing that had just begun."""
    assembler = EpisodeAssembler(expected_steps=T)
    records = full(3)
    feed(assembler, records[:2])
    assembler.restart_sim("sim_0")
    assert feed(assembler, records[2:]) == [3]
    assert sum(assembler.counters.dropped.values()) == 0


def test_flush_drops_open_episodes() -> None:
    assembler = EpisodeAssembler()
    feed(assembler, full(0)[:2], "a")
    feed(assembler, full(0)[:3], "b")
    assembler.flush()
    assert assembler.counters.dropped[DropReason.INCOMPLETE] == 2
    assert assembler.open_sims() == []


def test_stored_episode_is_bit_identical_to_direct_construction() -> None:
    records = full(2)
    assembled = EpisodeAssembler(expected_steps=T)
    episodes = [e for r in records if (e := assembled.add("s", r)) is not None]
    assert episodes[0].episode.equals(episode_from_records(records))


def test_bad_expected_steps() -> None:
    with pytest.raises(ValueError, match="expected_steps"):
        EpisodeAssembler(expected_steps=0)


def test_a_sim_that_left_costs_only_its_open_episode() -> None:
    assembler = EpisodeAssembler(expected_steps=3)
    assert feed(assembler, full(0), "sim_a") == [0]
    feed(assembler, full(0)[:2], "sim_b")
    assembler.drop_open("sim_b")  # sim_b's host left mid-episode
    assembler.drop_open("sim_a")  # nothing open: nothing dropped
    assert assembler.counters.dropped[DropReason.INCOMPLETE] == 1 and assembler.open_sims() == []
    assert feed(assembler, full(1), "sim_a") == [1] and assembler.counters.stored == 2
