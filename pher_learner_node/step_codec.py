"""One sim's step-record decode and joint-command encode for the policy and the learner, from its spec.

The policy and the learner handle every step record of every sim, so the decode sits on the hot path.
Both methods use the contract's fast decoder (:class:`pher_msgs_py.fast_codec.StepDecoder`, the same one
the sim and ``RosGoalEnv`` use), which accepts only the canonical layout with valid values; anything
else is handed to ``StepRecord.from_msg``, which raises the precise :class:`~pher_msgs_py.ContractError`
(or, for a valid record in a non-canonical layout, returns it). So both accept and reject exactly what
``StepRecord.from_msg`` does (tested). :meth:`StepCodec.command` builds the JointCommand's fields from a
cached layout (the same as ``JointCommand.to_labelled``; :func:`pher_msgs_py.ros_messages.to_msg` makes the
message). No ROS is imported here: a message is anything shaped like a ``Float64MultiArray``.

The policy node reads its step subscriptions raw and publishes serialized commands: :meth:`StepCodec.decode`
also takes the CDR bytes (:class:`~pher_msgs_py.fast_codec.RawStepCodec`; bytes in any other layout are read
by :mod:`pher_msgs_py.cdr` and take the path above), and :meth:`StepCodec.command_bytes` writes the command's
CDR bytes. That skips building ten ``MultiArrayDimension`` objects per record and three per command in Python.

:class:`BatchCodec` does the same for the sims of one step batch (a sim process stepping several envs).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from pher_msgs_py import ContractError, EnvSpec, StepRecord
from pher_msgs_py.batch_codec import RawCommandBatchCodec, RawStepBatchCodec
from pher_msgs_py.cdr import record_array
from pher_msgs_py.errors import Violation
from pher_msgs_py.fast_codec import DecodedStep, RawCommandCodec, RawStepCodec, StepDecoder, command_dims
from pher_msgs_py.labelled import LabelledArray, Layout, MultiArray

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

    @classmethod
    def of(cls, sim_id: str, decoded: DecodedStep, received_s: float) -> StepView:
        """The view of a record decoded by the fast codecs (one sim's, or one of a step batch's)."""
        return cls(sim_id, decoded.episode, decoded.step, decoded.observation, decoded.desired_goal, decoded.done,
                   received_s)  # fmt: skip


class StepCodec:
    """Fast checked decode of a sim's step messages and encode of its commands (see module doc)."""

    def __init__(self, spec: EnvSpec) -> None:
        self.spec = spec
        self._decoder = StepDecoder(spec.sizes)
        self._raw_decoder = RawStepCodec(spec.sizes)
        self._command_layout = Layout(tuple(command_dims(spec.action_size)))
        self._raw_command = RawCommandCodec(spec.action_size)

    def _decoded(self, message: MultiArray | bytes) -> DecodedStep | StepRecord:
        """The fast decode, else the reference one (which raises the precise ContractError)."""
        if isinstance(message, bytes):
            decoded = self._raw_decoder.decode(message)
            if decoded is not None:
                return decoded
            message = record_array(message, "StepRecord")
        decoded = self._decoder.decode(message)
        return decoded if decoded is not None else StepRecord.from_msg(message, self.spec.sizes)

    def decode(self, message: MultiArray | bytes, received_s: float) -> StepView:
        """The checked record, sliced for acting; ContractError if it is no valid record of this sim's spec.

        ``message`` may be the serialized CDR bytes of a raw subscription."""
        decoded = self._decoded(message)
        if isinstance(decoded, StepRecord):  # valid, but not in the canonical layout the sim publishes
            raise ContractError("StepRecord", "layout", Violation.BAD_LAYOUT, "does not match the sim's spec")
        return StepView.of(self.spec.sim_id, decoded, received_s)

    def record(self, message: MultiArray | bytes) -> StepRecord:
        """The full, validated StepRecord: what ``StepRecord.from_msg`` returns, faster."""
        decoded = self._decoded(message)
        return decoded if isinstance(decoded, StepRecord) else decoded.to_record()

    def command(self, episode: int, step: int, action: npt.NDArray[Any]) -> LabelledArray:
        """The JointCommand fields for (episode, step) (equal to ``JointCommand.to_labelled``'s)."""
        values = np.empty(2 + self.spec.action_size, dtype=np.float64)
        values[0], values[1] = episode, step
        values[2:] = action
        return LabelledArray(self._command_layout, values)

    def command_bytes(self, episode: int, step: int, action: npt.NDArray[Any]) -> bytes:
        """The serialized CDR bytes of :meth:`command`'s message, for a raw publish (equal but for padding)."""
        return self._raw_command.encode(episode, step, np.asarray(action, dtype=np.float64))


class BatchCodec:
    """The sims of one step batch (:mod:`pher_msgs_py.batch`) that this side serves, from their specs.

    Sims join one by one as their specs arrive; a batch naming a sim not joined yet is rejected whole
    (ContractError), as is any other invalid batch, and the lockstep sim republishes it after its timeout."""

    def __init__(self, batch_id: str) -> None:
        self.batch_id = batch_id
        self.specs: list[EnvSpec] = []
        self._index: dict[str, int] = {}
        self._steps: RawStepBatchCodec | None = None
        self._commands: RawCommandBatchCodec | None = None

    def add(self, spec: EnvSpec) -> None:
        if spec.batch != self.batch_id:
            raise ValueError(f"sim {spec.sim_id} is served by batch {spec.batch!r}, not {self.batch_id!r}")
        if spec.sim_id in self._index:
            return
        self._index[spec.sim_id] = len(self.specs)
        self.specs.append(spec)
        self._steps = RawStepBatchCodec([(s.sim_id, s.sizes) for s in self.specs])
        self._commands = RawCommandBatchCodec([(s.sim_id, s.action_size) for s in self.specs])

    def records(self, raw: bytes) -> list[tuple[str, DecodedStep]]:
        """Every record of a serialized step batch, checked; ContractError if the batch is invalid."""
        assert self._steps is not None, "no sim joined yet"
        return [(self.specs[i].sim_id, decoded) for i, decoded in self._steps.records(raw)]

    def command_bytes(self, commands: list[tuple[str, int, int, npt.NDArray[Any]]]) -> bytes:
        """The serialized command batch of ``(sim_id, episode, step, action)``, in order."""
        assert self._commands is not None, "no sim joined yet"
        entries = [(self._index[sim_id], episode, step, np.asarray(action, dtype=np.float64))
                   for sim_id, episode, step, action in commands]  # fmt: skip
        return self._commands.encode(entries)
