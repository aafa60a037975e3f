"""Float64MultiArray layouts rosbags has read: the recorder's fast path for the per-step topics
(``/pher/<sim>/step``, ``/pher/<batch>/step_batch``, the commands).

The recorder checks that rosbags can read every message before it stores the wire bytes
(:func:`~pher_msgs_py.bag.cdr.make_rosbags_readable`). For a step record that check, a full
``deserialize_cdr``, was about 40 % of ``BagRecorderCore.write``; at full speed the recorder is the
process that falls behind and loses messages, so that cost matters.

Whether rosbags reads a ``Float64MultiArray`` depends only on its *structure*: XCDR1 little endian is
the encapsulation header, the layout (dimension count; per dimension the label, size and stride), the
``data_offset``, the data length, alignment padding, then the doubles. The bytes before the doubles
(a :class:`~pher_msgs_py.fast_codec.LayoutPrefix`, padding bytes excluded, since a parser skips them)
fix how every field is parsed and where the message ends, and any 8 bytes are a float64. So:

    rosbags read message m of a topic as it came off the wire, and
    message m' has the same meaningful prefix bytes and the same length
    ⟹ rosbags reads m' the same way (and its closing flags sit at the same byte offsets).

A :class:`KnownLayout` is learned from a message rosbags read unchanged (never from a re-encoded one,
and only in the prefix's canonical form, ``data_offset`` 0); any message that does not match it takes
the full check, after which its layout is learned too. Messages that need re-encoding (an empty
``data``, for one) never match a learned layout: their length or layout differs.

A topic keeps up to :data:`MAX_LAYOUTS_PER_TOPIC` layouts (the oldest learned is dropped first): a per-sim
topic has one, a step batch's topic usually two (every sim once, and every sim twice when each closed an
episode and began the next in one round) and a few more for republishes of some sims
(:mod:`pher_msgs_py.bag.recorder` counts each batch's closing records through its layout, parsed once).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from pher_msgs_py.batch import SEPARATOR
from pher_msgs_py.fast_codec import LayoutPrefix
from pher_msgs_py.labelled import DimensionLike
from pher_msgs_py.step import SEGMENTS
from pher_msgs_py.topics import SIM_ID_PATTERN

FLOAT64_MULTI_ARRAY = "std_msgs/msg/Float64MultiArray"
EPISODE_END_LABELS = ("terminated", "truncated")
MAX_LAYOUTS_PER_TOPIC = 64
_DOUBLE = struct.Struct("<d")

BatchEpisodeEnds = tuple[tuple[str, tuple[int, ...]], ...]
"""Per record of a step batch, in order: its sim id and where its ``terminated`` and ``truncated`` values sit."""


def episode_end_strides(dims: Sequence[DimensionLike], total: int) -> tuple[int, ...]:
    """Where a step record's ``terminated`` and ``truncated`` values sit in its data: the strides of the
    size-1 segments with those labels inside ``total`` doubles (the one definition the recorder's two
    paths share: :meth:`KnownLayout.closes_episode` and :func:`pher_msgs_py.bag.recorder.closes_episode`)."""
    return tuple(
        int(dim.stride) for dim in dims if dim.label in EPISODE_END_LABELS and dim.size == 1 and 0 <= dim.stride < total
    )


def batch_episode_end_strides(dims: Sequence[DimensionLike], total: int) -> BatchEpisodeEnds:
    """Where each record of a step batch (:mod:`pher_msgs_py.batch`) keeps its ``terminated`` and ``truncated``
    values: per record, in order, its sim id (the labels' prefix) and the strides of its size-1
    ``<sim>/terminated`` and ``<sim>/truncated`` segments inside ``total`` doubles.

    A record begins at each ``<sim>/episode`` label and wherever the prefix changes, so a sim that closes an
    episode and begins the next in one batch has two records. Labels without a valid sim id prefix belong to
    no record; records without either segment are left out. Like :func:`episode_end_strides` this only
    locates values (the one definition of both recorder paths) and validates nothing else."""
    records: list[tuple[str, list[int]]] = []
    for dim in dims:
        sim_id, separator, segment = dim.label.rpartition(SEPARATOR)
        if not separator or not SIM_ID_PATTERN.match(sim_id):
            continue
        if segment == SEGMENTS[0] or not records or records[-1][0] != sim_id:
            records.append((sim_id, []))
        if segment in EPISODE_END_LABELS and dim.size == 1 and 0 <= dim.stride < total:
            records[-1][1].append(int(dim.stride))
    return tuple((sim_id, tuple(strides)) for sim_id, strides in records if strides)


@dataclass(frozen=True)
class KnownLayout:
    """The layout of a ``Float64MultiArray`` rosbags has read; ``episode_end_offsets``: the byte offsets of
    its ``terminated`` and ``truncated`` doubles (size-1 segments inside the data); ``batch_episode_ends``:
    the same per record, read as a step batch's (empty for any other layout)."""

    prefix: LayoutPrefix
    episode_end_offsets: tuple[int, ...]
    batch_episode_ends: BatchEpisodeEnds = ()

    @classmethod
    def learn(cls, decoded: Any, data: bytes) -> KnownLayout | None:
        """From rosbags' message ``decoded`` of the bytes ``data``; None when they are not the prefix's
        canonical form (``data_offset`` ≠ 0, or bytes the prefix would not match)."""
        layout = decoded.layout
        if layout.data_offset != 0:
            return None
        total = len(decoded.data)
        prefix = LayoutPrefix(layout.dim, total)
        if not prefix.matches(data):
            return None
        start = len(prefix.data)
        offsets = tuple(start + 8 * stride for stride in episode_end_strides(layout.dim, total))
        batch_ends = tuple(
            (sim_id, tuple(start + 8 * stride for stride in strides))
            for sim_id, strides in batch_episode_end_strides(layout.dim, total)
        )
        return cls(prefix, offsets, batch_ends)

    def matches(self, data: bytes) -> bool:
        """``data`` has this layout and length, so rosbags reads it (module docstring)."""
        return self.prefix.matches(data)

    def closes_episode(self, data: bytes) -> bool:
        """For ``data`` that :meth:`matches`: ``terminated`` or ``truncated`` is 1.0, as
        :func:`pher_msgs_py.bag.recorder.closes_episode` reads it from the decoded message."""
        return any(_DOUBLE.unpack_from(data, offset)[0] == 1.0 for offset in self.episode_end_offsets)

    def batch_closed_episodes(self, data: bytes) -> list[str]:
        """For ``data`` that :meth:`matches`, read as a step batch: the sim id of each record with ``terminated``
        or ``truncated`` 1.0, in order (a sim twice if it closed two), as
        :func:`pher_msgs_py.bag.recorder.batch_closed_episodes` reads them from the decoded message."""
        return [
            sim_id
            for sim_id, offsets in self.batch_episode_ends
            if any(_DOUBLE.unpack_from(data, offset)[0] == 1.0 for offset in offsets)
        ]


class _TopicLayouts:
    """One topic's learned layouts, by message length, at most :data:`MAX_LAYOUTS_PER_TOPIC` (oldest dropped)."""

    def __init__(self) -> None:
        self.learned: list[KnownLayout] = []
        self.by_length: dict[int, list[KnownLayout]] = {}

    def match(self, data: bytes) -> KnownLayout | None:
        for layout in self.by_length.get(len(data), ()):
            if layout.matches(data):
                return layout
        return None

    def add(self, layout: KnownLayout) -> None:
        if len(self.learned) >= MAX_LAYOUTS_PER_TOPIC:
            oldest = self.learned.pop(0)
            same_length = self.by_length[oldest.prefix.length]
            same_length.remove(oldest)
            if not same_length:
                del self.by_length[oldest.prefix.length]
        self.learned.append(layout)
        self.by_length.setdefault(layout.prefix.length, []).append(layout)


class KnownLayouts:
    """The learned layouts per topic (only ``Float64MultiArray`` topics are learned; see the module docstring)."""

    def __init__(self) -> None:
        self._by_topic: dict[str, _TopicLayouts] = {}
        self.fast = 0
        """Messages that matched a learned layout (the full check skipped)."""

    def match(self, topic: str, data: bytes) -> KnownLayout | None:
        """A layout of the topic that ``data`` matches (counted), else None: check ``data`` in full."""
        layouts = self._by_topic.get(topic)
        layout = None if layouts is None else layouts.match(data)
        if layout is not None:
            self.fast += 1
        return layout

    def learn(self, topic: str, msgtype: str, decoded: Any, data: bytes) -> None:
        """After rosbags read ``data`` unchanged as ``decoded``: remember its layout for ``topic`` (a message
        that matched none of the topic's layouts; one not in the prefix's canonical form is not learned)."""
        if msgtype != FLOAT64_MULTI_ARRAY:
            return
        layout = KnownLayout.learn(decoded, data)
        if layout is not None:
            self._by_topic.setdefault(topic, _TopicLayouts()).add(layout)
