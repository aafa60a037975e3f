"""The step record: one atomic ``std_msgs/Float64MultiArray`` per simulator step.

Segments, in order (see :mod:`pher_msgs_py.labelled` for the layout convention):

    episode, step                         exact integer ids (float64, exact up to 2**53)
    observation, achieved_goal, desired_goal
    action       the action applied to reach this step (zeros at step 0)
    reward       the reward of that transition (0 at step 0)
    terminated, truncated, is_success     0 or 1

Step 0 of an episode marks its start; the message with ``terminated`` or ``truncated`` = 1 closes it.
Every value must be finite. The stream of these records alone is a complete, replayable record of
every episode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pher_msgs_py import labelled
from pher_msgs_py.errors import ContractError, Violation
from pher_msgs_py.labelled import FloatArray, LabelledArray, MultiArray

RECORD = "StepRecord"
SCALAR_SEGMENTS = ("episode", "step")
VECTOR_SEGMENTS = ("observation", "achieved_goal", "desired_goal", "action")
FLAG_SEGMENTS = ("terminated", "truncated", "is_success")
SEGMENTS = (*SCALAR_SEGMENTS, *VECTOR_SEGMENTS, "reward", *FLAG_SEGMENTS)


@dataclass(frozen=True)
class SegmentSizes:
    """Sizes of a task's vectors, as announced in its spec."""

    observation: int
    goal: int
    action: int


@dataclass(frozen=True, eq=False)
class StepRecord:
    """One simulator step; see the module docstring."""

    episode: int
    step: int
    observation: FloatArray
    achieved_goal: FloatArray
    desired_goal: FloatArray
    action: FloatArray
    reward: float
    terminated: bool
    truncated: bool
    is_success: bool

    def __post_init__(self) -> None:
        labelled.check_integer_field(RECORD, "episode", self.episode)
        labelled.check_integer_field(RECORD, "step", self.step)
        for name in VECTOR_SEGMENTS:
            vector = labelled.as_vector(RECORD, name, getattr(self, name))
            labelled.require_finite(RECORD, name, vector)
            object.__setattr__(self, name, vector)
        if self.achieved_goal.size != self.desired_goal.size:
            raise ContractError(
                RECORD,
                "desired_goal",
                Violation.WRONG_SIZE,
                f"has size {self.desired_goal.size}, achieved_goal has {self.achieved_goal.size}",
            )
        reward = float(self.reward)
        if not math.isfinite(reward):
            labelled.require_finite(RECORD, "reward", np.asarray([reward]))  # raises, naming the value
        object.__setattr__(self, "reward", reward)

    @property
    def sizes(self) -> SegmentSizes:
        return SegmentSizes(self.observation.size, self.desired_goal.size, self.action.size)

    @property
    def done(self) -> bool:
        """True when this record closes its episode."""
        return self.terminated or self.truncated

    def to_labelled(self) -> LabelledArray:
        """The ``Float64MultiArray`` fields (:func:`pher_msgs_py.ros_messages.to_msg` makes the message)."""
        vectors = (self.observation, self.achieved_goal, self.desired_goal, self.action)  # non-empty, float64
        sizes = [(name, 1) for name in SCALAR_SEGMENTS]
        sizes += [(name, vector.size) for name, vector in zip(VECTOR_SEGMENTS, vectors, strict=True)]
        sizes += [(name, 1) for name in ("reward", *FLAG_SEGMENTS)]
        tail = (self.reward, float(self.terminated), float(self.truncated), float(self.is_success))
        data = np.concatenate((np.array([self.episode, self.step], dtype=np.float64), *vectors, np.array(tail)))
        return LabelledArray(labelled.layout_of(sizes), data)

    @classmethod
    def from_msg(cls, message: MultiArray, sizes: SegmentSizes | None = None) -> StepRecord:
        """Decode and validate; ``sizes`` (from the spec) pins the vector lengths."""
        vector_sizes: dict[str, int | None] = dict.fromkeys(VECTOR_SEGMENTS)
        if sizes is not None:
            vector_sizes = {
                "observation": sizes.observation,
                "achieved_goal": sizes.goal,
                "desired_goal": sizes.goal,
                "action": sizes.action,
            }
        expected = [(name, vector_sizes.get(name, 1)) for name in SEGMENTS]
        segments = labelled.decode(message, RECORD, expected)
        for name in SEGMENTS:
            labelled.require_finite(RECORD, name, segments[name])
        values = {
            name: labelled.scalar(RECORD, name, segments[name]) for name in (*SCALAR_SEGMENTS, "reward", *FLAG_SEGMENTS)
        }
        return cls(
            episode=labelled.integer_value(RECORD, "episode", values["episode"]),
            step=labelled.integer_value(RECORD, "step", values["step"]),
            observation=segments["observation"],
            achieved_goal=segments["achieved_goal"],
            desired_goal=segments["desired_goal"],
            action=segments["action"],
            reward=values["reward"],
            terminated=labelled.flag_value(RECORD, "terminated", values["terminated"]),
            truncated=labelled.flag_value(RECORD, "truncated", values["truncated"]),
            is_success=labelled.flag_value(RECORD, "is_success", values["is_success"]),
        )

    def equals(self, other: StepRecord) -> bool:
        """Bit-exact equality (float64 bytes of every vector)."""
        return (
            (self.episode, self.step, self.terminated, self.truncated, self.is_success)
            == (other.episode, other.step, other.terminated, other.truncated, other.is_success)
            and np.float64(self.reward).tobytes() == np.float64(other.reward).tobytes()
            and all(getattr(self, n).tobytes() == getattr(other, n).tobytes() for n in VECTOR_SEGMENTS)
        )
