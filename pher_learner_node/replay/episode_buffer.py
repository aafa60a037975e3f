"""Whole episodes in a ring of one preallocated float32 array of per-step records.

Capacity is given in transitions and stored as ``E = capacity_transitions // T`` episode slots of
``T = max_episode_steps`` transitions each; transition ``(slot e, step t)`` has the flat id
``e T + t`` (what the samplers and sum trees index). Slots fill 0, 1, ..., E-1 and then wrap
around, overwriting the oldest episode, so the live ids are always ``0 .. size T - 1``.

Layout (array of structures): ``record[E, T+1, W]``, ``W = obs + 2 goal + act``, one row per step
``t = 0..T`` with the columns ``[observation_t | achieved_goal_t | desired_goal_t | action_t]``
(row T has no desired goal or action: those columns stay 0). ``observation[E, T+1, obs]``,
``achieved_goal[E, T+1, goal]``, ``desired_goal[E, T, goal]`` and ``action[E, T, act]`` are views of
its columns. A transition ``(e, t)`` needs rows t and t+1 only (o_t, g_t, a_t; o_{t+1}, ag_{t+1}),
which lie next to each other in memory, so a batch of B random transitions touches B pairs of
adjacent rows instead of 5 B scattered rows of four arrays (:meth:`EpisodeBuffer.transition_rows`;
the HER gather is memory-latency bound). Values are float32, copied in from the float64
:class:`Episode`. Rewards are not stored: they are recomputed by the env's ``compute_reward`` for
whichever goal a sample ends up with.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import numpy.typing as npt

from pher_learner_node.episode import Episode, EpisodeDims

IntArray = npt.NDArray[np.int64]
StoreArray = npt.NDArray[np.float32]

_ARRAY_NAMES = ("observation", "achieved_goal", "desired_goal", "action")


class EpisodeShapeError(ValueError):
    """An episode does not match the buffer's dims or episode length."""


class RecordColumns:
    """Column slices of a step record: ``[observation | achieved_goal | desired_goal | action]``."""

    def __init__(self, dims: EpisodeDims) -> None:
        o, g, a = dims.observation, dims.goal, dims.action
        self.observation = slice(0, o)
        self.achieved_goal = slice(o, o + g)
        self.desired_goal = slice(o + g, o + 2 * g)
        self.action = slice(o + 2 * g, o + 2 * g + a)
        self.width = o + 2 * g + a


class EpisodeBuffer:
    """Ring buffer of complete episodes of fixed length ``steps``."""

    def __init__(self, dims: EpisodeDims, steps: int, capacity_transitions: int) -> None:
        if not isinstance(steps, int) or steps < 1:
            raise ValueError(f"steps must be a positive int, got {steps!r}")
        if capacity_transitions < steps:
            raise ValueError(f"capacity_transitions={capacity_transitions} holds no episode of {steps} steps")
        self.dims = dims
        self.steps = steps
        self.capacity_episodes = capacity_transitions // steps
        e, t = self.capacity_episodes, steps
        self.columns = RecordColumns(dims)
        self.record: StoreArray = np.zeros((e, t + 1, self.columns.width), np.float32)
        """``[E, T+1, W]`` per-step records (module docstring); the named arrays below are views."""
        self._rows = self.record.reshape(e * (t + 1), self.columns.width)
        self.observation: StoreArray = self.record[:, :, self.columns.observation]
        self.achieved_goal: StoreArray = self.record[:, :, self.columns.achieved_goal]
        self.desired_goal: StoreArray = self.record[:, :t, self.columns.desired_goal]
        self.action: StoreArray = self.record[:, :t, self.columns.action]
        self.size = 0
        """Number of stored episodes (<= capacity_episodes)."""
        self.next_slot = 0
        """Slot the next episode is written to."""
        self.episodes_added = 0
        """Episodes ever added (including overwritten ones)."""

    @property
    def capacity_transitions(self) -> int:
        return self.capacity_episodes * self.steps

    @property
    def transitions_stored(self) -> int:
        return self.size * self.steps

    def transition_ids(self, slot: int) -> IntArray:
        """Flat ids ``slot T + t`` of the T transitions of one slot."""
        return slot * self.steps + np.arange(self.steps, dtype=np.int64)

    def add(self, episode: Episode) -> int:
        """Copy ``episode`` into the next slot (overwriting the oldest when full); returns the slot."""
        if episode.steps != self.steps:
            raise EpisodeShapeError(f"episode has T={episode.steps} transitions, buffer expects {self.steps}")
        if episode.dims != self.dims:
            raise EpisodeShapeError(f"episode dims {episode.dims} differ from buffer dims {self.dims}")
        for name in _ARRAY_NAMES:
            array = getattr(episode, name)
            if not np.all(np.isfinite(array)):
                raise EpisodeShapeError(f"episode.{name} contains NaN or inf")
        slot = self.next_slot
        self.observation[slot] = episode.observation
        self.achieved_goal[slot] = episode.achieved_goal
        self.desired_goal[slot] = episode.desired_goal
        self.action[slot] = episode.action
        self.next_slot = (slot + 1) % self.capacity_episodes
        self.size = min(self.size + 1, self.capacity_episodes)
        self.episodes_added += 1
        return slot

    def split(self, transition_id: IntArray) -> tuple[IntArray, IntArray]:
        """Flat ids → (slot, step)."""
        return transition_id // self.steps, transition_id % self.steps

    def transition_rows(self, episode: IntArray, time: IntArray) -> StoreArray:
        """``[B, 2, W]``: the records of steps t and t+1 of each transition ``(episode, time)``.

        One gather of the rows ``r, r+1`` (``r = e (T+1) + t``), interleaved so that each
        transition's two rows are read, and written, next to each other.
        """
        row = self._row(episode, time)
        pairs = np.empty((row.size, 2), np.int64)
        pairs[:, 0] = row
        pairs[:, 1] = row + 1
        return np.take(self._rows, pairs.reshape(-1), axis=0).reshape(row.size, 2, self.columns.width)

    def achieved_goal_rows(self, episode: IntArray, step: IntArray) -> StoreArray:
        """``achieved_goal[episode, step]`` (step in 0..T), gathered as whole records."""
        rows = np.take(self._rows, self._row(episode, step), axis=0)
        return np.ascontiguousarray(rows[:, self.columns.achieved_goal])

    def _row(self, episode: IntArray, step: IntArray) -> IntArray:
        """Row ``e (T+1) + t`` of step t of slot e in the flat ``[E (T+1), W]`` view of the records."""
        return np.asarray(episode * (self.steps + 1) + step, dtype=np.int64)

    def state_dict(self) -> dict[str, object]:
        """The stored episodes (only the filled slots) and the ring counters."""
        state: dict[str, object] = {
            "size": self.size,
            "next_slot": self.next_slot,
            "episodes_added": self.episodes_added,
            "steps": self.steps,
            "capacity_episodes": self.capacity_episodes,
        }
        for name in _ARRAY_NAMES:
            state[name] = getattr(self, name)[: self.size].copy()
        return state

    def load_state_dict(self, state: Mapping[str, object]) -> None:
        for key, expected in (("steps", self.steps), ("capacity_episodes", self.capacity_episodes)):
            if state[key] != expected:
                raise ValueError(f"replay buffer state has {key}={state[key]}, this buffer has {expected}")
        size = int(state["size"])  # type: ignore[call-overload]
        for name in _ARRAY_NAMES:
            array = np.asarray(state[name])
            target = getattr(self, name)
            if array.shape != (size, *target.shape[1:]):
                raise ValueError(
                    f"replay buffer state {name} has shape {array.shape}, expected {(size, *target.shape[1:])}"
                )
            target[:size] = array
            target[size:] = 0.0
        self.size = size
        self.next_slot = int(state["next_slot"])  # type: ignore[call-overload]
        self.episodes_added = int(state["episodes_added"])  # type: ignore[call-overload]
