"""One sim's step-record decode and joint-command encode for the policy and the learner, from its spec.

The policy and the learner handle every step record of every sim, so the decode sits on the hot path.
Both methods use the contract's fast decoder (:class:`pher_msgs_py.fast_codec.StepDecoder`, the same one
the sim and ``RosGoalEnv`` use), which accepts only the canonical layout with valid values; anything
else is handed to ``StepRecord.from_msg``, which raises the precise :class:`~pher_msgs_py.ContractError`
(or, for a valid record in a non-canonical layout, returns it). So both accept and reject exactly what
``StepRecord.from_msg`` does (tested). :meth:`StepCodec.command` builds the JointCommand message from a
cached layout (the same bytes as ``JointCommand.to_msg``).
"""

from __future__ import annotations

import array
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from std_msgs.msg import Float64MultiArray, MultiArrayLayout

from pher_msgs_py import ContractError, EnvSpec, StepRecord
from pher_msgs_py.errors import Violation
from pher_msgs_py.fast_codec import DecodedStep, StepDecoder, command_dims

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
        self._decoder = StepDecoder(spec.sizes)
        self._command_dims = command_dims(spec.action_size)

    def _decoded(self, message: Float64MultiArray) -> DecodedStep | StepRecord:
        """The fast decode, else the reference one (which raises the precise ContractError)."""
        decoded = self._decoder.decode(message)
        return decoded if decoded is not None else StepRecord.from_msg(message, self.spec.sizes)

    def decode(self, message: Float64MultiArray, received_s: float) -> StepView:
        """The checked record, sliced for acting; ContractError if it is no valid record of this sim's spec."""
        decoded = self._decoded(message)
        if isinstance(decoded, StepRecord):  # valid, but not in the canonical layout the sim publishes
            raise ContractError("StepRecord", "layout", Violation.BAD_LAYOUT, "does not match the sim's spec")
        return StepView(self.spec.sim_id, decoded.episode, decoded.step, decoded.observation,
                        decoded.desired_goal, decoded.done, received_s)  # fmt: skip

    def record(self, message: Float64MultiArray) -> StepRecord:
        """The full, validated StepRecord: what ``StepRecord.from_msg`` returns, faster."""
        decoded = self._decoded(message)
        return decoded if isinstance(decoded, StepRecord) else decoded.to_record()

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
