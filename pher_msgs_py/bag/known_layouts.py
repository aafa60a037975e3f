"""Float64MultiArray layouts rosbags has read: the recorder's fast path for the per-step topics.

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
the full check, which also re-learns the topic's layout. Messages that need re-encoding (an empty
``data``, for one) never match a learned layout: their length or layout differs.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from pher_msgs_py.fast_codec import Dimension, LayoutPrefix

FLOAT64_MULTI_ARRAY = "std_msgs/msg/Float64MultiArray"
EPISODE_END_LABELS = ("terminated", "truncated")
_DOUBLE = struct.Struct("<d")


def episode_end_strides(dims: Sequence[Dimension], total: int) -> tuple[int, ...]:
    """Where a step record's ``terminated`` and ``truncated`` values sit in its data: the strides of the
    size-1 segments with those labels inside ``total`` doubles (the one definition the recorder's two
    paths share: :meth:`KnownLayout.closes_episode` and :func:`pher_msgs_py.bag.recorder.closes_episode`)."""
    return tuple(
        int(dim.stride) for dim in dims if dim.label in EPISODE_END_LABELS and dim.size == 1 and 0 <= dim.stride < total
    )


@dataclass(frozen=True)
class KnownLayout:
    """The layout of a ``Float64MultiArray`` rosbags has read; ``episode_end_offsets``: the byte offsets of
    its ``terminated`` and ``truncated`` doubles (size-1 segments inside the data)."""

    prefix: LayoutPrefix
    episode_end_offsets: tuple[int, ...]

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
        offsets = tuple(len(prefix.data) + 8 * stride for stride in episode_end_strides(layout.dim, total))
        return cls(prefix, offsets)

    def matches(self, data: bytes) -> bool:
        """``data`` has this layout and length, so rosbags reads it (module docstring)."""
        return self.prefix.matches(data)

    def closes_episode(self, data: bytes) -> bool:
        """For ``data`` that :meth:`matches`: ``terminated`` or ``truncated`` is 1.0, as
        :func:`pher_msgs_py.bag.recorder.closes_episode` reads it from the decoded message."""
        return any(_DOUBLE.unpack_from(data, offset)[0] == 1.0 for offset in self.episode_end_offsets)


class KnownLayouts:
    """The last learned layout per topic (only ``Float64MultiArray`` topics are learned)."""

    def __init__(self) -> None:
        self._by_topic: dict[str, KnownLayout] = {}
        self.fast = 0
        """Messages that matched a learned layout (the full check skipped)."""

    def match(self, topic: str, data: bytes) -> KnownLayout | None:
        """The topic's layout if ``data`` matches it (counted), else None: check ``data`` in full."""
        layout = self._by_topic.get(topic)
        if layout is None or not layout.matches(data):
            return None
        self.fast += 1
        return layout

    def learn(self, topic: str, msgtype: str, decoded: Any, data: bytes) -> None:
        """After rosbags read ``data`` unchanged as ``decoded``: remember its layout for ``topic``."""
        if msgtype != FLOAT64_MULTI_ARRAY:
            return
        layout = KnownLayout.learn(decoded, data)
        if layout is None:
            self._by_topic.pop(topic, None)
        else:
            self._by_topic[topic] = layout
