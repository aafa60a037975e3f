"""Episode assembly: step records of many sims → complete episodes, keyed by (sim_id, episode).

A pure state machine (no ROS), fed one :class:`~pher_msgs_py.StepRecord` at a time by the learner node
(live), by bag ingestion (recorded) or by tests. An episode is stored only if it is complete: steps
``0, 1, …, T`` arrive in order with no gap and no conflicting duplicate, the record at ``T`` closes it
(``terminated`` or ``truncated``), and, when ``expected_steps`` is set, ``T == expected_steps``.

Rules, per sim (``last`` is the step of the last accepted record of the open episode):

    record                                   action
    ---------------------------------------  ------------------------------------------------
    same (episode, step) as last, same bytes  a lockstep republish (step 0 too): ignored, counted apart
    same (episode, step) as last, other bytes DUPLICATE: the open episode is dropped
    step 0, episode id already completed      DUPLICATE: dropped, counted
    step 0, an episode is open                the open one is dropped INCOMPLETE; start anew
    step 0                                   start the episode
    step == last + 1, same episode            appended; if it closes the episode, emit it
    any other step / other episode id         OUT_OF_ORDER: the open episode is dropped
    vector sizes differ from the episode's    MALFORMED: the open episode is dropped

Records of a dropped episode that arrive after the drop are ignored until the next step 0.
:meth:`EpisodeAssembler.restart_sim` (the sim re-announced a changed spec: respawned or re-seeded) forgets
its completed ids, since a respawned sim may number from 0 again, and keeps its open episode: if a crash
cut that episode, the new process's first step 0 drops it (rule above), and if the records of a new
episode overtook the spec message, dropping the open episode would lose a complete one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from pher_learner_node.episode import Episode
from pher_msgs_py.step import StepRecord


class DropReason(Enum):
    """Why an episode was not stored."""

    INCOMPLETE = "incomplete"
    OUT_OF_ORDER = "out_of_order"
    DUPLICATE = "duplicate"
    MALFORMED = "malformed"


@dataclass(frozen=True)
class AssembledEpisode:
    """A complete episode and where it came from."""

    sim_id: str
    episode_id: int
    episode: Episode


@dataclass
class AssemblyCounters:
    """Running counts; ``dropped`` has one entry per :class:`DropReason`."""

    stored: int = 0
    republished_ignored: int = 0
    dropped: dict[DropReason, int] = field(default_factory=lambda: dict.fromkeys(DropReason, 0))

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())


@dataclass
class _OpenEpisode:
    episode_id: int
    records: list[StepRecord]


def episode_from_records(records: Sequence[StepRecord]) -> Episode:
    """Records of steps 0..T → an :class:`Episode` of T transitions (see episode.py for the shapes).

    Step k (k >= 1) carries the action applied in step k-1, the reward of that transition and the
    success after it, so transition t uses ``records[t]`` for the state and ``records[t + 1]`` for
    action, reward and success.
    """
    if len(records) < 2:
        raise ValueError(f"an episode needs at least steps 0 and 1, got {len(records)} record(s)")
    return Episode(
        observation=np.stack([r.observation for r in records]),
        achieved_goal=np.stack([r.achieved_goal for r in records]),
        desired_goal=np.stack([r.desired_goal for r in records[:-1]]),
        action=np.stack([r.action for r in records[1:]]),
        reward=np.array([r.reward for r in records[1:]], dtype=np.float64),
        is_success=np.array([float(r.is_success) for r in records[1:]], dtype=np.float64),
    )


class EpisodeAssembler:
    """Assembles complete episodes from interleaved step streams; see the module docstring."""

    def __init__(self, expected_steps: int | None = None) -> None:
        if expected_steps is not None and expected_steps < 1:
            raise ValueError(f"expected_steps must be >= 1 or None, got {expected_steps}")
        self.expected_steps = expected_steps
        self.counters = AssemblyCounters()
        self._open: dict[str, _OpenEpisode] = {}
        self._completed: dict[str, set[int]] = {}

    def open_sims(self) -> list[str]:
        return sorted(self._open)

    def _drop(self, sim_id: str, reason: DropReason) -> None:
        self._open.pop(sim_id, None)
        self.counters.dropped[reason] += 1

    def add(self, sim_id: str, record: StepRecord) -> AssembledEpisode | None:
        """Feed one record; returns the episode it completes, if any."""
        completed = self._completed.setdefault(sim_id, set())
        current = self._open.get(sim_id)
        if current is not None and record.episode == current.episode_id and record.step == current.records[-1].step:
            if record.equals(current.records[-1]):
                self.counters.republished_ignored += 1  # a lockstep republish, step 0 included
            else:
                self._drop(sim_id, DropReason.DUPLICATE)
            return None
        if record.step == 0:
            if current is not None:
                self._drop(sim_id, DropReason.INCOMPLETE)
            if record.episode in completed:
                self.counters.dropped[DropReason.DUPLICATE] += 1
                return None
            self._open[sim_id] = _OpenEpisode(record.episode, [record])
            return self._close_if_done(sim_id, record)
        if current is None:
            return None  # the rest of an episode that was already dropped (or began before we listened)
        last = current.records[-1]
        if record.episode != current.episode_id or record.step != last.step + 1:
            self._drop(sim_id, DropReason.OUT_OF_ORDER)
            return None
        if record.sizes != last.sizes:
            self._drop(sim_id, DropReason.MALFORMED)
            return None
        current.records.append(record)
        return self._close_if_done(sim_id, record)

    def _close_if_done(self, sim_id: str, record: StepRecord) -> AssembledEpisode | None:
        if not record.done:
            return None
        current = self._open.pop(sim_id)
        steps = len(current.records) - 1
        if steps < 1 or (self.expected_steps is not None and steps != self.expected_steps):
            self.counters.dropped[DropReason.INCOMPLETE] += 1
            return None
        self._completed[sim_id].add(current.episode_id)
        self.counters.stored += 1
        return AssembledEpisode(sim_id, current.episode_id, episode_from_records(current.records))

    def restart_sim(self, sim_id: str) -> None:
        """The sim re-announced a changed spec: forget its completed ids, keep its open episode (see above)."""
        self._completed.pop(sim_id, None)

    def drop_open(self, sim_id: str) -> None:
        """The sim is gone (its host left): its open episode, if any, is dropped as INCOMPLETE."""
        if sim_id in self._open:
            self._drop(sim_id, DropReason.INCOMPLETE)

    def flush(self) -> None:
        """End of input (e.g. end of a bag): every open episode is dropped as INCOMPLETE."""
        for sim_id in list(self._open):
            self._drop(sim_id, DropReason.INCOMPLETE)
