"""Fast paths of the batch codecs (:mod:`pher_msgs_py.batch`): serialized CDR bytes, cached layouts.

A batch's layout depends on which sims' records it carries and in which order, so a codec is built for the
fixed list of one batch's sims and caches the :class:`~pher_msgs_py.fast_codec.LayoutPrefix` of each
sequence of sim indices it writes or has read. A round's layout is almost always one of two: every sim
once (a step), or every sim twice (each episode closed and restarted in the same round, which happens
when the envs run in step, as they do from the first reset). Both are known from the start; any other
sequence (a timeout's republish of some sims, a reset of one) is decoded through the reference decoder
once and then learned, up to ``max_layouts`` layouts.

As with the per-sim fast codecs, a decoder accepts exactly the canonical layout with valid values and
otherwise falls back to the reference decoder, which raises the precise :class:`ContractError`; so every
batch is accepted or rejected as :func:`pher_msgs_py.batch.decode_steps` / ``decode_commands`` would (tested).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence

import numpy as np

from pher_msgs_py import batch
from pher_msgs_py.cdr import record_array
from pher_msgs_py.fast_codec import (
    DecodedStep,
    LayoutPrefix,
    StepDecoder,
    _exact_id,
    _layout,
    command_segments,
    record_values,
    step_segments,
)
from pher_msgs_py.labelled import FloatArray
from pher_msgs_py.step import SegmentSizes, StepRecord

MAX_LAYOUTS = 64


class _Layouts:
    """LayoutPrefixes by sequence of sim indices, and by message length for decoding."""

    def __init__(self, sim_ids: Sequence[str], segments: Sequence[Sequence[tuple[str, int]]], max_layouts: int) -> None:
        self.sim_ids = tuple(sim_ids)
        self._segments = segments
        self.totals = [sum(size for _, size in s) for s in segments]
        """Doubles per record, per sim."""
        self._by_indices: dict[tuple[int, ...], tuple[LayoutPrefix, tuple[int, ...]]] = {}
        self._by_length: dict[int, list[tuple[LayoutPrefix, tuple[int, ...], tuple[int, ...]]]] = {}
        self._max = max_layouts

    def get(self, indices: tuple[int, ...]) -> tuple[LayoutPrefix, tuple[int, ...]]:
        """The prefix and each record's offset in the doubles; built (and kept for decoding) on first use."""
        found = self._by_indices.get(indices)
        if found is not None:
            return found
        labelled = [
            (batch.batch_label(self.sim_ids[i], name), size) for i in indices for name, size in self._segments[i]
        ]
        dims, _expected, total = _layout(labelled)
        offsets = tuple(np.cumsum([0, *(self.totals[i] for i in indices)])[:-1].tolist())
        entry = (LayoutPrefix(dims, total), offsets)
        if len(self._by_indices) < self._max:
            self._by_indices[indices] = entry
            self._by_length.setdefault(entry[0].length, []).append((entry[0], indices, offsets))
        return entry

    def match(self, raw: bytes) -> tuple[LayoutPrefix, tuple[int, ...], tuple[int, ...]] | None:
        for candidate in self._by_length.get(len(raw), ()):
            if candidate[0].matches(raw):
                return candidate
        return None


def _indices(sim_ids: Sequence[str], named: Sequence[str]) -> tuple[int, ...]:
    position = {sim_id: i for i, sim_id in enumerate(sim_ids)}
    return tuple(position[name] for name in named)


class RawStepBatchCodec:
    """One batch's step records ↔ serialized ``StepBatch`` bytes (see the module docstring)."""

    def __init__(self, sims: Sequence[tuple[str, SegmentSizes]], max_layouts: int = MAX_LAYOUTS) -> None:
        if not sims:
            raise ValueError("a batch serves at least one sim")
        self.sim_ids = tuple(sim_id for sim_id, _ in sims)
        if len(set(self.sim_ids)) != len(self.sim_ids):
            raise ValueError(f"sim ids repeat in {self.sim_ids}")
        self.sizes = {sim_id: sizes for sim_id, sizes in sims}
        self._decoders = [StepDecoder(sizes) for _, sizes in sims]
        self._layouts = _Layouts(self.sim_ids, [step_segments(sizes) for _, sizes in sims], max_layouts)
        every = tuple(range(len(sims)))
        self._layouts.get(every)
        self._layouts.get(tuple(i for i in every for _ in range(2)))

    def encode(self, entries: Sequence[tuple[int, StepRecord]]) -> bytes:
        """``(sim index, record)`` pairs, in order; equal to ``serialize_message(to_msg(batch.encode_steps(...)))``
        in every byte but alignment padding (tested)."""
        prefix, _offsets = self._layouts.get(tuple(i for i, _ in entries))
        return prefix.data + np.concatenate([record_values(record) for _, record in entries]).tobytes()

    def decode(self, raw: bytes) -> list[tuple[int, DecodedStep]] | None:
        """The fast path only: None for a layout not cached or any invalid value."""
        matched = self._layouts.match(raw)
        if matched is None:
            return None
        prefix, indices, offsets = matched
        data = np.frombuffer(raw, dtype=np.float64, offset=len(prefix.data))
        out = []
        for index, offset in zip(indices, offsets, strict=True):
            decoded = self._decoders[index].decode_data(data[offset : offset + self._layouts.totals[index]])
            if decoded is None:
                return None
            out.append((index, decoded))
        return out

    def records(self, raw: bytes) -> list[tuple[int, DecodedStep]]:
        """Every record of a serialized batch, fast or through the reference decoder; ContractError if invalid."""
        fast = self.decode(raw)
        if fast is not None:
            return fast
        decoded = batch.decode_steps(record_array(raw, batch.STEP_BATCH), self.sizes)
        indices = _indices(self.sim_ids, [sim_id for sim_id, _ in decoded])
        self._layouts.get(indices)  # learned: the next batch of this shape takes the fast path
        return [(i, DecodedStep.from_record(record)) for i, (_, record) in zip(indices, decoded, strict=True)]


class RawCommandBatchCodec:
    """One batch's joint commands ↔ serialized ``CommandBatch`` bytes."""

    def __init__(self, sims: Sequence[tuple[str, int]], max_layouts: int = MAX_LAYOUTS) -> None:
        if not sims:
            raise ValueError("a batch serves at least one sim")
        self.sim_ids = tuple(sim_id for sim_id, _ in sims)
        self.action_sizes = {sim_id: size for sim_id, size in sims}
        self._layouts = _Layouts(self.sim_ids, [command_segments(size) for _, size in sims], max_layouts)
        self._layouts.get(tuple(range(len(sims))))

    def encode(self, entries: Sequence[tuple[int, int, int, FloatArray]]) -> bytes:
        """``(sim index, episode, step, action)``, in order (same bytes as ``batch.encode_commands`` but padding)."""
        prefix, _offsets = self._layouts.get(tuple(entry[0] for entry in entries))
        parts = [
            np.concatenate((np.array([episode, step], dtype=np.float64), action))
            for _, episode, step, action in entries
        ]
        return prefix.data + np.concatenate(parts).tobytes()

    def decode(self, raw: bytes) -> list[tuple[int, int, int, FloatArray]] | None:
        matched = self._layouts.match(raw)
        if matched is None:
            return None
        prefix, indices, offsets = matched
        values = struct.unpack_from(f"<{(len(raw) - len(prefix.data)) // 8}d", raw, len(prefix.data))
        if not all(map(math.isfinite, values)):
            return None
        out = []
        for index, offset in zip(indices, offsets, strict=True):
            episode, step = values[offset], values[offset + 1]
            if not (_exact_id(episode) and _exact_id(step)):
                return None
            action = np.array(values[offset + 2 : offset + self._layouts.totals[index]], dtype=np.float64)
            out.append((index, int(episode), int(step), action))
        return out

    def commands(self, raw: bytes) -> list[tuple[int, int, int, FloatArray]]:
        """Every command of a serialized batch; ContractError if invalid."""
        fast = self.decode(raw)
        if fast is not None:
            return fast
        decoded = batch.decode_commands(record_array(raw, batch.COMMAND_BATCH), self.action_sizes)
        indices = _indices(self.sim_ids, [sim_id for sim_id, _ in decoded])
        self._layouts.get(indices)
        return [(i, c.episode, c.step, c.action) for i, (_, c) in zip(indices, decoded, strict=True)]
