"""Fast paths of the contract codecs for the per-step hot paths (same wire format, same acceptance).

``pher_msgs_py`` is the reference: a general labelled-segment codec that validates everything and builds
validated dataclasses. Per env step that costs ~0.1-0.3 ms of Python on each side, a sizeable share of a
~1 ms MuJoCo step. Here the layout of one sim is fixed by its spec, so:

- :class:`RawStepCodec` / :class:`RawCommandCodec` write and read the serialized CDR bytes directly: for a
  fixed layout they are a constant prefix plus the raw doubles (publishers take bytes, subscriptions can be
  raw), which skips rclpy's per-field (de)serialization of the layout;
- every decoder (:class:`CommandDecoder`, :class:`StepDecoder`, the raw ones) accepts only the canonical layout
  (exact labels, sizes and strides, ``data_offset`` 0, finite values, exact non-negative integer ids, 0/1 flags)
  and returns ``None`` for anything else, so the caller falls back to the reference decoder, which raises the
  typed ``ContractError``. Every message a fast decoder accepts is accepted by the reference decoder with the
  same values (tested), so the fast paths change timings only.

Users: the sim node and ``RosGoalEnv`` (raw bytes), the policy and learner nodes
(``pher_learner_node.step_codec``, on deserialized messages).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pher_msgs_py import SegmentSizes, StepRecord
from pher_msgs_py.labelled import MAX_EXACT_INTEGER, Dimension, DimensionLike, FloatArray, MultiArray
from pher_msgs_py.step import SEGMENTS


def _layout(segments: list[tuple[str, int]]) -> tuple[list[Dimension], list[tuple[str, int, int]], int]:
    dims = []
    expected = []
    offset = 0
    for label, size in segments:
        dims.append(Dimension(label, size, offset))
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


def command_segments(action_size: int) -> list[tuple[str, int]]:
    """The JointCommand layout: episode, step, action."""
    return [("episode", 1), ("step", 1), ("action", action_size)]


def command_dims(action_size: int) -> list[Dimension]:
    """The canonical JointCommand layout dimensions, as ``JointCommand.to_labelled`` writes them."""
    return _layout(command_segments(action_size))[0]


def _matches(message: MultiArray, expected: list[tuple[str, int, int]], total: int) -> FloatArray | None:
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
    return data if data.size == total else None


def _exact_id(value: float) -> bool:
    return 0 <= value <= MAX_EXACT_INTEGER and value == int(value)


def _flag(value: float) -> bool:
    return value == 0.0 or value == 1.0


class CommandDecoder:
    """Canonical ``JointCommand`` messages → ``(episode, step, action)``; None means "use the reference"."""

    def __init__(self, action_size: int) -> None:
        _dims, self._expected, self._total = _layout(command_segments(action_size))

    def decode(self, message: MultiArray) -> tuple[int, int, FloatArray] | None:
        data = _matches(message, self._expected, self._total)
        if data is None or not np.isfinite(data).all():
            return None
        episode, step = float(data[0]), float(data[1])
        if not (_exact_id(episode) and _exact_id(step)):
            return None
        return int(episode), int(step), data[2:].copy()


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
        slices = {label: slice(stride, stride + size) for label, size, stride in self._expected}
        self._vector_slices = tuple(slices[name] for name in ("observation", "achieved_goal", "desired_goal", "action"))

    def decode(self, message: MultiArray) -> DecodedStep | None:
        data = _matches(message, self._expected, self._total)  # layout and length; values: decode_data
        return None if data is None else self.decode_data(data)

    def decode_data(self, data: FloatArray) -> DecodedStep | None:
        """Value checks on the flat data of a message whose layout already matched."""
        if data.size != self._total or not np.isfinite(data).all():
            return None
        episode, step = data[:2].tolist()
        reward, terminated, truncated, success = data[-4:].tolist()  # python floats: cheap scalar checks
        if not (_exact_id(episode) and _exact_id(step) and _flag(terminated) and _flag(truncated) and _flag(success)):
            return None
        data = data.copy()
        observation, achieved_goal, desired_goal, action = self._vector_slices
        return DecodedStep(
            int(episode),
            int(step),
            data[observation],
            data[achieved_goal],
            data[desired_goal],
            data[action],
            reward,
            terminated == 1.0,
            truncated == 1.0,
            success == 1.0,
        )


# ---- serialized (CDR) fast paths ------------------------------------------------------------------------
# For a fixed layout, the CDR bytes of a Float64MultiArray are a constant prefix (encapsulation header, the
# layout, the data length and its alignment padding) followed by the raw little-endian doubles. Building or
# parsing that directly skips rclpy's per-field (de)serialization of the ten MultiArrayDimension objects.


class LayoutPrefix:
    """The CDR bytes before the doubles, and a mask of the bytes that carry meaning (not alignment padding).

    XCDR1 little endian: a 4-byte encapsulation header, then (offsets counted after it) the ``dim`` sequence
    length; per dimension the label (uint32 length incl. NUL, the bytes, NUL), ``size`` and ``stride`` (uint32,
    4-aligned); ``data_offset``; the data length; the doubles 8-aligned. Padding bytes are written as zeros
    here; other writers (Fast CDR) may leave anything there, which the mask ignores when reading.
    """

    def __init__(self, dims: Sequence[DimensionLike], total: int) -> None:
        """``dims``: the layout's dimensions (plain, rclpy's or rosbags' ``MultiArrayDimension``); ``total``: the doubles."""
        body = bytearray()
        meaningful: list[bool] = []

        def pad(alignment: int) -> None:
            while len(body) % alignment:
                body.append(0)
                meaningful.append(False)

        def put(data: bytes) -> None:
            body.extend(data)
            meaningful.extend([True] * len(data))

        put(len(dims).to_bytes(4, "little"))
        for dim in dims:
            pad(4)
            label = dim.label.encode() + b"\0"
            put(len(label).to_bytes(4, "little"))
            put(label)
            pad(4)
            put(int(dim.size).to_bytes(4, "little"))
            put(int(dim.stride).to_bytes(4, "little"))
        pad(4)
        put((0).to_bytes(4, "little"))  # data_offset
        put(total.to_bytes(4, "little"))
        pad(8)
        self.data = b"\x00\x01\x00\x00" + bytes(body)
        self.mask = np.frombuffer(b"\xff" * 4 + bytes(0xFF if m else 0 for m in meaningful), dtype=np.uint8)
        self._masked = np.frombuffer(self.data, dtype=np.uint8) & self.mask
        self.length = len(self.data) + 8 * total

    def matches(self, raw: bytes) -> bool:
        """``raw`` has exactly this layout and length (ignoring padding bytes)."""
        if len(raw) != self.length:
            return False
        if raw[: len(self.data)] == self.data:  # zero padding, as this codec and Fast CDR write it: one memcmp
            return True
        head = np.frombuffer(raw, dtype=np.uint8, count=len(self.data))
        return bool(np.array_equal(head & self.mask, self._masked))


def record_values(record: StepRecord) -> FloatArray:
    """The record's ``data`` vector in the canonical segment order (what ``record.to_labelled().data`` holds)."""
    tail = np.array(
        [record.reward, float(record.terminated), float(record.truncated), float(record.is_success)], dtype=np.float64
    )
    head = np.array([record.episode, record.step], dtype=np.float64)
    return np.concatenate((head, record.observation, record.achieved_goal, record.desired_goal, record.action, tail))


class RawStepCodec:
    """Step records ↔ serialized ``Float64MultiArray`` bytes, for raw publishers and subscriptions.

    ``encode`` equals ``serialize_message(to_msg(record))`` in every byte but alignment padding (tested).
    ``decode`` accepts only bytes with exactly this layout and length (then the same value checks as :class:`StepDecoder`) and
    returns None otherwise, so the caller deserializes and uses the reference decoder.
    """

    def __init__(self, sizes: SegmentSizes) -> None:
        dims, _expected, self._total = _layout(step_segments(sizes))
        self._prefix = LayoutPrefix(dims, self._total)
        self._decoder = StepDecoder(sizes)

    def encode(self, record: StepRecord) -> bytes:
        return self._prefix.data + record_values(record).tobytes()

    def decode(self, raw: bytes) -> DecodedStep | None:
        if not self._prefix.matches(raw):
            return None
        data = np.frombuffer(raw, dtype=np.float64, offset=len(self._prefix.data))
        return self._decoder.decode_data(data)


class RawCommandCodec:
    """Joint commands ↔ serialized bytes (same contract as :class:`RawStepCodec`)."""

    def __init__(self, action_size: int) -> None:
        dims, _expected, self._total = _layout(command_segments(action_size))
        self._prefix = LayoutPrefix(dims, self._total)
        self._doubles = struct.Struct(f"<{self._total}d")

    def encode(self, episode: int, step: int, action: FloatArray) -> bytes:
        return self._prefix.data + np.concatenate((np.array([episode, step], dtype=np.float64), action)).tobytes()

    def decode(self, raw: bytes) -> tuple[int, int, FloatArray] | None:
        if not self._prefix.matches(raw):
            return None
        values = self._doubles.unpack_from(raw, len(self._prefix.data))  # python floats: exact, cheaper than numpy
        if not all(map(math.isfinite, values)):
            return None
        episode, step = values[0], values[1]
        if not (_exact_id(episode) and _exact_id(step)):
            return None
        return int(episode), int(step), np.array(values[2:], dtype=np.float64)
