"""Whole episodes in a ring of preallocated numpy arrays.

Capacity is given in transitions and stored as ``E = capacity_transitions // T`` episode slots of
``T = max_episode_steps`` transitions each; transition ``(slot e, step t)`` has the flat id
``e T + t`` (what the samplers and sum trees index). Slots fill 0, 1, ..., E-1 and then wrap
around, overwriting the oldest episode, so the live ids are always ``0 .. size T - 1``.

Arrays (float32, copied in from the float64 :class:`Episode`):
``observation[E, T+1, obs]``, ``achieved_goal[E, T+1, goal]``, ``desired_goal[E, T, goal]``,
``action[E, T, act]``. Rewards are not stored: they are recomputed by the env's ``compute_reward``
for whichever goal a sample ends up with.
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
        self.observation: StoreArray = np.zeros((e, t + 1, dims.observation), np.float32)
        self.achieved_goal: StoreArray = np.zeros((e, t + 1, dims.goal), np.float32)
        self.desired_goal: StoreArray = np.zeros((e, t, dims.goal), np.float32)
        self.action: StoreArray = np.zeros((e, t, dims.action), np.float32)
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
