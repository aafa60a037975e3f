"""One complete episode of a goal-conditioned task, as the replay buffer stores it.

An episode of ``T`` transitions holds ``T + 1`` observations and achieved goals (the state
before each action plus the final state) and ``T`` of everything that belongs to a transition:

    observation[t], achieved_goal[t]   state s_t            t = 0 .. T
    desired_goal[t]                    goal g of step t     t = 0 .. T-1
    action[t]                          a_t applied in s_t   t = 0 .. T-1
    reward[t]                          r(ag_{t+1}, g)       t = 0 .. T-1
    is_success[t]                      success after a_t    t = 0 .. T-1

This is the ROS-free record that the learner's episode assembly builds from step messages and
that the in-process trainer builds from gymnasium rollouts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class EpisodeDims:
    """Sizes of one task's vectors."""

    observation: int
    goal: int
    action: int

    def __post_init__(self) -> None:
        for name in ("observation", "goal", "action"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"EpisodeDims.{name} must be a positive int, got {value!r}")


@dataclass(frozen=True, eq=False)
class Episode:
    """A complete episode; see the module docstring for the shapes."""

    observation: FloatArray
    achieved_goal: FloatArray
    desired_goal: FloatArray
    action: FloatArray
    reward: FloatArray
    is_success: FloatArray

    def __post_init__(self) -> None:
        steps = self.action.shape[0] if self.action.ndim == 2 else -1
        if steps < 1:
            raise ValueError(f"Episode.action must be (T, action_dim) with T >= 1, got {self.action.shape}")
        expected = {
            "observation": steps + 1,
            "achieved_goal": steps + 1,
            "desired_goal": steps,
            "reward": steps,
            "is_success": steps,
        }
        for name, rows in expected.items():
            array = getattr(self, name)
            if array.shape[0] != rows:
                raise ValueError(f"Episode.{name} has {array.shape[0]} rows, expected {rows} for T={steps}")
        if self.achieved_goal.shape[1:] != self.desired_goal.shape[1:]:
            raise ValueError(
                f"achieved_goal {self.achieved_goal.shape} and desired_goal {self.desired_goal.shape} differ"
            )

    @property
    def steps(self) -> int:
        """Number of transitions T."""
        return int(self.action.shape[0])

    @property
    def dims(self) -> EpisodeDims:
        return EpisodeDims(
            observation=int(self.observation.shape[1]),
            goal=int(self.desired_goal.shape[1]),
            action=int(self.action.shape[1]),
        )

    def equals(self, other: Episode) -> bool:
        """Bit-exact equality of every array (NaN-aware, dtype-aware)."""
        names = ("observation", "achieved_goal", "desired_goal", "action", "reward", "is_success")
        return all(
            getattr(self, n).dtype == getattr(other, n).dtype
            and getattr(self, n).shape == getattr(other, n).shape
            and getattr(self, n).tobytes() == getattr(other, n).tobytes()
            for n in names
        )
