"""Fast, checked codec of one sim's step records and joint commands, built from the sim's spec.

The policy and the learner handle every step record of every sim, so the decode sits on the hot path.
:meth:`StepCodec.decode` checks the message against the spec's layout (labels, sizes, offsets: one
tuple comparison; length; finiteness of what it returns; integer ids) and slices out what acting needs;
:meth:`StepCodec.record` returns the full validated :class:`~pher_msgs_py.StepRecord`, accepting and
rejecting exactly what ``StepRecord.from_msg`` does (tested), about twice as fast. Anything unusual is
handed to ``StepRecord.from_msg``, which raises the precise :class:`~pher_msgs_py.ContractError`.
:meth:`StepCodec.command` builds the JointCommand message from a cached layout (the same bytes as
``JointCommand.to_msg``).
"""

from __future__ import annotations

import array
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout

from pher_msgs_py import ContractError, EnvSpec, StepRecord
from pher_msgs_py.errors import Violation
from pher_msgs_py.step import SEGMENTS

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class StepView:
    """What acting needs from one step record."""

    sim_id: str
    episode: int
    step: int
    observation: FloatArray
    desired_goal: FloatArray
    done: bool
    received_s: float


class StepCodec:
    """Fast checked decode of a sim's step messages and encode of its commands (see module doc)."""

    def __init__(self, spec: EnvSpec) -> None:
        self.spec = spec
        sizes = {"observation": spec.observation_size, "achieved_goal": spec.goal_size,
                 "desired_goal": spec.goal_size, "action": spec.action_size}  # fmt: skip
        layout: list[tuple[str, int, int]] = []
        offset = 0
        self.offsets: dict[str, int] = {}
        for name in SEGMENTS:
            size = sizes.get(name, 1)
            layout.append((name, size, offset))
            self.offsets[name] = offset
            offset += size
        self.layout = tuple(layout)
        self.length = offset
        self._command_dims = [
            MultiArrayDimension(label="episode", size=1, stride=0),
            MultiArrayDimension(label="step", size=1, stride=1),
            MultiArrayDimension(label="action", size=spec.action_size, stride=2),
        ]

    def decode(self, message: Float64MultiArray, received_s: float) -> StepView:
        """Checked slice of ``message``; ContractError if it does not match the spec's layout."""
        dims = message.layout.dim
        signature = tuple((d.label, d.size, d.stride) for d in dims)
        data = np.frombuffer(message.data, dtype=np.float64) if len(message.data) else np.zeros(0)
        if signature != self.layout or message.layout.data_offset != 0 or data.size != self.length:
            StepRecord.from_msg(message, self.spec.sizes)  # raises the precise ContractError
            raise ContractError("StepRecord", "layout", Violation.BAD_LAYOUT, "does not match the sim's spec")
        o = self.offsets
        observation = data[o["observation"] : o["observation"] + self.spec.observation_size]
        goal = data[o["desired_goal"] : o["desired_goal"] + self.spec.goal_size]
        episode, step = data[0], data[1]
        if not (np.isfinite(observation).all() and np.isfinite(goal).all()):
            StepRecord.from_msg(message, self.spec.sizes)
            raise ContractError("StepRecord", "observation", Violation.NON_FINITE, "contains NaN or inf")
        if not (episode == int(episode) >= 0 and step == int(step) >= 0 and episode <= 2**53 and step <= 2**53):
            StepRecord.from_msg(message, self.spec.sizes)
            raise ContractError("StepRecord", "episode", Violation.NON_INTEGER, f"bad ids {episode}, {step}")
        done = bool(data[o["terminated"]] == 1.0 or data[o["truncated"]] == 1.0)
        return StepView(self.spec.sim_id, int(episode), int(step), observation, goal, done, received_s)

    def record(self, message: Float64MultiArray) -> StepRecord:
        """The full, validated StepRecord (what ``StepRecord.from_msg`` returns, ~2x faster).

        The layout is checked with one tuple comparison; anything unusual (layout, flags, ids) goes
        through ``StepRecord.from_msg``, which raises the precise ContractError.
        """
        dims = message.layout.dim
        signature = tuple((d.label, d.size, d.stride) for d in dims)
        data = np.frombuffer(message.data, dtype=np.float64) if len(message.data) else np.zeros(0)
        if signature != self.layout or message.layout.data_offset != 0 or data.size != self.length:
            return StepRecord.from_msg(message, self.spec.sizes)
        o, spec = self.offsets, self.spec
        flags = data[o["terminated"] : o["terminated"] + 3]
        episode, step = data[0], data[1]
        if not (
            np.all((flags == 0.0) | (flags == 1.0))
            and episode == int(episode) >= 0
            and step == int(step) >= 0
            and max(episode, step) <= 2**53
        ):
            return StepRecord.from_msg(message, self.spec.sizes)
        return StepRecord(
            episode=int(episode),
            step=int(step),
            observation=data[o["observation"] : o["observation"] + spec.observation_size].copy(),
            achieved_goal=data[o["achieved_goal"] : o["achieved_goal"] + spec.goal_size].copy(),
            desired_goal=data[o["desired_goal"] : o["desired_goal"] + spec.goal_size].copy(),
            action=data[o["action"] : o["action"] + spec.action_size].copy(),
            reward=float(data[o["reward"]]),
            terminated=bool(flags[0] == 1.0),
            truncated=bool(flags[1] == 1.0),
            is_success=bool(flags[2] == 1.0),
        )

    def command(self, episode: int, step: int, action: npt.NDArray[Any]) -> Float64MultiArray:
        """The JointCommand message for (episode, step) (same bytes as ``JointCommand.to_msg``)."""
        message = Float64MultiArray()
        message.layout = MultiArrayLayout(dim=self._command_dims, data_offset=0)
        values = np.empty(2 + self.spec.action_size, dtype=np.float64)
        values[0], values[1] = episode, step
        values[2:] = action
        data = array.array("d")
        data.frombytes(values.tobytes())
        message.data = data
        return message
