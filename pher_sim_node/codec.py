"""Fast paths of the contract codecs for the lockstep hot path (same wire format, same acceptance).

``pher_msgs_py`` is the reference: a general labelled-segment codec that validates everything and builds
validated dataclasses. Per env step that costs ~0.1-0.3 ms of Python on each side, a sizeable share of a
~1 ms MuJoCo step. Here the layout of one sim is fixed by its spec, so:

- :class:`StepEncoder` writes a ``StepRecord`` into a message whose layout is built once;
  its bytes equal ``record.to_msg()``'s (tested);
- :class:`CommandDecoder` / :class:`StepDecoder` accept only the canonical layout (exact labels, sizes and
  strides, ``data_offset`` 0, finite values, exact non-negative integer ids, 0/1 flags) and return ``None``
  for anything else, so the caller falls back to the reference decoder, which raises the typed
  ``ContractError``. Every message a fast decoder accepts is accepted by the reference decoder with the same
  values (tested), so the fast path changes timings only.
"""

from __future__ import annotations

import array
from dataclasses import dataclass

import numpy as np
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from pher_msgs_py import SegmentSizes, StepRecord
from pher_msgs_py.labelled import MAX_EXACT_INTEGER, FloatArray
from pher_msgs_py.step import SEGMENTS


def _layout(segments: list[tuple[str, int]]) -> tuple[list[MultiArrayDimension], list[tuple[str, int, int]], int]:
    dims = []
    expected = []
    offset = 0
    for label, size in segments:
        dims.append(MultiArrayDimension(label=label, size=size, stride=offset))
        expected.append((label, size, offset))
        offset += size
    return dims, expected, offset


def step_segments(sizes: SegmentSizes) -> list[tuple[str, int]]:
    vector = {
        "observation": sizes.observation,
        "achieved_goal": sizes.goal,
        "desired_goal": sizes.goal,
        "action": sizes.action,
    }
    return [(name, vector.get(name, 1)) for name in SEGMENTS]


def _matches(message: Float64MultiArray, expected: list[tuple[str, int, int]], total: int) -> FloatArray | None:
    layout = message.layout
    if layout.data_offset != 0:
        return None
    dims = layout.dim
    if len(dims) != len(expected):
        return None
    for dim, (label, size, stride) in zip(dims, expected, strict=True):
        if dim.size != size or dim.stride != stride or dim.label != label:
            return None
    data = np.frombuffer(message.data, dtype=np.float64)
    if data.size != total or not np.isfinite(data).all():
        return None
    return data


def _exact_id(value: float) -> bool:
    return 0 <= value <= MAX_EXACT_INTEGER and value == int(value)


class StepEncoder:
    """``StepRecord`` → ``Float64MultiArray`` for one sim's sizes."""

    def __init__(self, sizes: SegmentSizes) -> None:
        self._dims, _expected, self._total = _layout(step_segments(sizes))

    def encode(self, record: StepRecord) -> Float64MultiArray:
        message = Float64MultiArray()
        message.layout.dim = self._dims
        head = np.array([record.episode, record.step], dtype=np.float64)
        tail = np.array(
            [record.reward, float(record.terminated), float(record.truncated), float(record.is_success)],
            dtype=np.float64,
        )
        data = array.array("d")
        data.frombytes(
            np.concatenate(
                (head, record.observation, record.achieved_goal, record.desired_goal, record.action, tail)
            ).tobytes()
        )
        message.data = data
        return message


class CommandDecoder:
    """Canonical ``JointCommand`` messages → ``(episode, step, action)``; None means "use the reference"."""

    def __init__(self, action_size: int) -> None:
        _dims, self._expected, self._total = _layout([("episode", 1), ("step", 1), ("action", action_size)])

    def decode(self, message: Float64MultiArray) -> tuple[int, int, FloatArray] | None:
        data = _matches(message, self._expected, self._total)
        if data is None:
            return None
        episode, step = float(data[0]), float(data[1])
        if not (_exact_id(episode) and _exact_id(step)):
            return None
        return int(episode), int(step), data[2:].copy()


class CommandEncoder:
    """``(episode, step, action)`` → ``JointCommand`` message bytes identical to ``JointCommand.to_msg()``."""

    def __init__(self, action_size: int) -> None:
        self._dims, _expected, self._total = _layout([("episode", 1), ("step", 1), ("action", action_size)])
        self._buffer = np.zeros(self._total, dtype=np.float64)

    def encode(self, episode: int, step: int, action: FloatArray) -> Float64MultiArray:
        buffer = self._buffer
        buffer[0], buffer[1] = episode, step
        buffer[2:] = action
        message = Float64MultiArray()
        message.layout.dim = self._dims
        data = array.array("d")
        data.frombytes(buffer.tobytes())
        message.data = data
        return message


@dataclass(frozen=True, eq=False)
class DecodedStep:
    """A step record decoded by :class:`StepDecoder` (views into one float64 copy of the message data)."""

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

    @property
    def done(self) -> bool:
        return self.terminated or self.truncated

    def to_record(self) -> StepRecord:
        return StepRecord(
            self.episode,
            self.step,
            self.observation.copy(),
            self.achieved_goal.copy(),
            self.desired_goal.copy(),
            self.action.copy(),
            self.reward,
            self.terminated,
            self.truncated,
            self.is_success,
        )

    @classmethod
    def from_record(cls, record: StepRecord) -> DecodedStep:
        return cls(
            record.episode,
            record.step,
            record.observation,
            record.achieved_goal,
            record.desired_goal,
            record.action,
            record.reward,
            record.terminated,
            record.truncated,
            record.is_success,
        )


class StepDecoder:
    """Canonical step messages → :class:`DecodedStep`; None means "use ``StepRecord.from_msg``"."""

    def __init__(self, sizes: SegmentSizes) -> None:
        segments = step_segments(sizes)
        _dims, self._expected, self._total = _layout(segments)
        self._slices = {label: slice(stride, stride + size) for label, size, stride in self._expected}

    def decode(self, message: Float64MultiArray) -> DecodedStep | None:
        data = _matches(message, self._expected, self._total)
        if data is None:
            return None
        episode, step = float(data[0]), float(data[1])
        flags = data[-3:]
        if not (_exact_id(episode) and _exact_id(step)) or not np.all((flags == 0.0) | (flags == 1.0)):
            return None
        data = data.copy()
        s = self._slices
        return DecodedStep(
            int(episode),
            int(step),
            data[s["observation"]],
            data[s["achieved_goal"]],
            data[s["desired_goal"]],
            data[s["action"]],
            float(data[s["reward"]][0]),
            bool(flags[0] == 1.0),
            bool(flags[1] == 1.0),
            bool(flags[2] == 1.0),
        )
