"""The robot a bridge drives: the class a user fills in (see docs/your_robot.md).

:class:`Robot` is what :class:`~pher_sim_node.robot_bridge.BridgeCore` calls, once per control period of the
bridge, on one thread (never concurrently):

- :meth:`Robot.reset` at the start of every episode (the first one with the bridge's ``seed``), then
  :meth:`Robot.next_goal`, the goal source, once: the episode's desired goal;
- every tick: :meth:`Robot.apply` with the action to hold for the coming period (already checked and clipped to
  :attr:`RobotSpec.action_low` / :attr:`RobotSpec.action_high`; not called at all while the e-stop is engaged),
  then :meth:`Robot.observe` and :meth:`Robot.achieved_goal`, the state that the next step record carries;
- :meth:`Robot.compute_reward` and :meth:`Robot.is_success` on that record's goals (optional: 0 and False
  when not overridden; the policy does not need them, evaluate.py and a learner do).

The observation and goals must mean what they meant in the env the policy was trained on: same order, units
and frame (docs/deploy.md §5). The bridge checks their sizes and finiteness and refuses a record that fails
(``RobotError``).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from pher_msgs_py.labelled import FloatArray


class RobotError(RuntimeError):
    """The robot returned what no step record may carry (wrong size, NaN or inf), or its spec is invalid."""


@dataclass(frozen=True)
class RobotSpec:
    """What the bridge announces in its ``EnvSpec``: the task the policy was trained on and the action's bounds."""

    env_id: str
    """The env id the policy was trained on (the policy node refuses a spec whose id differs from its file's)."""
    observation_size: int
    goal_size: int
    action_names: tuple[str, ...]
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]
    max_episode_steps: int
    """Ticks per episode; the record of the last one is truncated and the next episode starts."""
    joint_names: tuple[str, ...] = ()
    """Announced in the spec only; the bridge publishes no joint_states (the robot's own driver does)."""

    def __post_init__(self) -> None:
        if not self.env_id:
            raise RobotError("RobotSpec.env_id must be a non-empty string")
        for name in ("observation_size", "goal_size", "max_episode_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise RobotError(f"RobotSpec.{name} must be a positive int, got {value!r}")
        sizes = {len(self.action_names), len(self.action_low), len(self.action_high)}
        if len(sizes) != 1 or not self.action_names:
            raise RobotError(
                f"RobotSpec: action_names, action_low and action_high must have one equal, non-zero length, got "
                f"{len(self.action_names)}, {len(self.action_low)}, {len(self.action_high)}"
            )
        for low, high in zip(self.action_low, self.action_high, strict=True):
            if not (math.isfinite(low) and math.isfinite(high) and low < high):
                raise RobotError(f"RobotSpec: action bound [{low}, {high}] is not a finite interval")

    @property
    def action_size(self) -> int:
        return len(self.action_names)


class Robot(ABC):
    """A robot behind the bridge. Subclass it and fill in the abstract methods (module docstring)."""

    spec: RobotSpec
    """Set in ``__init__``."""

    @abstractmethod
    def reset(self, seed: int | None) -> None:
        """Bring the robot to the start of an episode and return when it is there. ``seed`` is the bridge's seed
        at the first episode and None afterwards (use it for any randomness of your own)."""

    @abstractmethod
    def next_goal(self) -> FloatArray:
        """The goal source: the desired goal of the episode that :meth:`reset` just started (``goal_size``)."""

    @abstractmethod
    def apply(self, action: FloatArray) -> None:
        """Send ``action`` (float64, within the spec's bounds) to the robot for the coming control period.
        Must return quickly: the bridge's tick waits for it."""

    @abstractmethod
    def observe(self) -> FloatArray:
        """The current observation (``observation_size``), as the trained env defines it."""

    @abstractmethod
    def achieved_goal(self) -> FloatArray:
        """The current achieved goal (``goal_size``), as the trained env defines it."""

    def compute_reward(self, achieved_goal: FloatArray, desired_goal: FloatArray) -> float:
        """The env's own reward of the state; 0 unless overridden (pass the env's ``compute_reward`` in)."""
        return 0.0

    def is_success(self, achieved_goal: FloatArray, desired_goal: FloatArray) -> bool:
        """Whether the state solves the task; False unless overridden."""
        return False

    def close(self) -> None:  # noqa: B027 - optional, like compute_reward
        """Release the robot (the bridge calls it once, when it stops)."""


def checked_vector(values: object, size: int, what: str) -> FloatArray:
    """``values`` as a float64 vector of ``size`` finite values, or :class:`RobotError` naming ``what``."""
    array = np.asarray(values, dtype=np.float64).reshape(-1)
    if array.shape != (size,):
        raise RobotError(f"{what} has {array.size} values, the spec says {size}")
    if not np.isfinite(array).all():
        raise RobotError(f"{what} contains NaN or inf: {array}")
    return array
