"""The ROS-free recorder core: ``(topic, msgtype, cdr_bytes, t_ns)`` → a directory of rosbag2 splits.

Layout written for ``record DIR``::

    DIR/split_0000/metadata.yaml + split_0000.mcap     a complete rosbag2 bag (version 9, MCAP, Jazzy types)
    DIR/split_0001/...

A split is closed (index and ``metadata.yaml`` written) after the message that completes its
``max_episodes``-th episode, or after the message that brings its payload to ``max_bytes``; the next
split opens on the next message. An episode is counted when a step record (``/pher/<sim>/step``) has
``terminated`` or ``truncated`` set, and for each record of a step batch (``/pher/<batch>/step_batch``,
:mod:`pher_msgs_py.batch`) that has, for the sim its labels name (a round where every sim closes an episode
and begins the next counts one per sim; a split may therefore close past ``max_episodes``). Each message is
written in exactly one split, so per-topic counts summed over the splits equal what was received; latched
topics (spec, goal) are therefore only in the split where they arrived (readers of a directory see all
splits; see :mod:`pher_msgs_py.bag.reader`).

Every message is stored as it came off the wire if rosbags reads it, else re-encoded
(:mod:`pher_msgs_py.bag.cdr`); a ``Float64MultiArray`` with the layout and length of one rosbags already
read on its topic skips that check (:mod:`pher_msgs_py.bag.known_layouts`).

Timestamps are the receive times the caller passes, made strictly increasing (``t = max(t, last + 1)``)
so that the time-ordered read-back of a bag reproduces the order of arrival exactly.

Each split is written by :class:`~pher_msgs_py.bag.split_writer.SplitWriter` (the ``mcap`` library, a
CRC per chunk), which writes a chunk every ``chunk_period_s`` and every ``chunk_bytes``. If the process
dies without :meth:`BagRecorderCore.close`, only the open split lacks its metadata, and what it wrote
up to its last chunk is recovered by ``pher-bag reindex`` (:mod:`pher_msgs_py.bag.reindex`).
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from rosbags.interfaces import Qos

from pher_msgs_py.bag.cdr import make_rosbags_readable
from pher_msgs_py.bag.errors import BagError
from pher_msgs_py.bag.known_layouts import KnownLayouts, batch_episode_end_strides, episode_end_strides
from pher_msgs_py.bag.metadata import BAG_VERSION
from pher_msgs_py.bag.split_writer import DEFAULT_CHUNK_BYTES, DEFAULT_CHUNK_PERIOD_S, SplitWriter
from pher_msgs_py.topics import sim_id_from_topic, step_batch_topic

__all__ = ["BAG_VERSION", "BagRecorderCore", "RecorderCounters", "SplitPolicy", "SplitState"]
CHECKSUM_FILE = "pher_checksums.yaml"
"""Written beside ``metadata.yaml`` after a split is closed: size and CRC32 of each storage file.

It covers the whole file (the summary too, where the chunk CRCs do not reach). Other rosbag2 readers
ignore the file."""
STEP_TYPE = "std_msgs/msg/Float64MultiArray"
SPLIT_PREFIX = "split_"


def split_name(index: int) -> str:
    return f"{SPLIT_PREFIX}{index:04d}"


def _split_index(name: str) -> int | None:
    digits = name.removeprefix(SPLIT_PREFIX)
    return int(digits) if name.startswith(SPLIT_PREFIX) and digits.isdigit() else None


def is_step_topic(topic: str) -> bool:
    return sim_id_from_topic(topic) is not None and topic.endswith("/step")


def is_step_batch_topic(topic: str) -> bool:
    """Exactly ``/pher/<batch>/step_batch`` (a per-sim ``/pher/<sim>/step`` never is one)."""
    batch_id = sim_id_from_topic(topic)
    return batch_id is not None and topic == step_batch_topic(batch_id)


@dataclass(frozen=True)
class SplitPolicy:
    """When the recorder closes a split and opens the next one."""

    max_episodes: int | None = None
    """Close after this many completed episodes (all sims together); None: no episode limit."""
    max_bytes: int | None = None
    """Close once the split's message payload reaches this many bytes; None: no size limit."""

    def __post_init__(self) -> None:
        for name in ("max_episodes", "max_bytes"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
                raise ValueError(f"SplitPolicy.{name} must be a positive int or None, got {value!r}")


@dataclass
class SplitState:
    """Counters of one split (open or closed)."""

    index: int
    path: Path
    messages: dict[str, int] = field(default_factory=dict)
    episodes: dict[str, int] = field(default_factory=dict)
    payload_bytes: int = 0

    @property
    def episode_count(self) -> int:
        return sum(self.episodes.values())


@dataclass
class RecorderCounters:
    """Totals over every split written so far."""

    messages: dict[str, int] = field(default_factory=dict)
    episodes: dict[str, int] = field(default_factory=dict)
    reencoded: dict[str, int] = field(default_factory=dict)
    """Messages whose wire bytes rosbags could not read, re-encoded (see :mod:`pher_msgs_py.bag.cdr`)."""
    splits_closed: int = 0


class BagRecorderCore:
    """Writes raw CDR messages into split rosbag2 bags under ``directory``; see the module docstring."""

    def __init__(
        self,
        directory: Path | str,
        policy: SplitPolicy | None = None,
        on_split_closed: Callable[[SplitState], None] | None = None,
        append: bool = False,
        chunk_bytes: int = DEFAULT_CHUNK_BYTES,
        chunk_period_s: float = DEFAULT_CHUNK_PERIOD_S,
    ) -> None:
        """``append``: continue after the highest ``split_NNNN`` already in ``directory`` (a respawned recorder).

        ``chunk_bytes``/``chunk_period_s``: write a chunk to disk at least this often (the loss bound of a kill).
        """
        self.directory = Path(directory)
        self.policy = policy or SplitPolicy()
        self.on_split_closed = on_split_closed
        existing = sorted(self.directory.iterdir()) if self.directory.exists() else []
        if existing and not append:
            raise BagError(f"{self.directory}: exists and is not empty, not overwriting")
        foreign = [p.name for p in existing if not (p.is_dir() and _split_index(p.name) is not None)]
        if foreign:
            raise BagError(f"{self.directory}: holds {foreign}, which are not {SPLIT_PREFIX}NNNN splits; not appending")
        self.directory.mkdir(parents=True, exist_ok=True)
        self.counters = RecorderCounters()
        self._next_index = max((_split_index(p.name) or 0 for p in existing), default=-1) + 1
        self.chunk_bytes = chunk_bytes
        self.chunk_period_s = chunk_period_s
        self._writer: SplitWriter | None = None
        self._split: SplitState | None = None
        self._last_t_ns = 0
        self._closed = False
        self._layouts = KnownLayouts()
        self._episode_topics: dict[str, tuple[bool, bool]] = {}
        """Per topic: (a per-sim step topic, a step batch topic), classified once."""

    @property
    def open_split(self) -> SplitState | None:
        return self._split

    def _open_split(self) -> tuple[SplitWriter, SplitState]:
        index = self._next_index
        self._next_index += 1
        path = self.directory / split_name(index)
        if path.exists():
            raise BagError(f"{path}: exists, not overwriting")
        writer = SplitWriter(path, self.chunk_bytes, self.chunk_period_s)
        self._writer, self._split = writer, SplitState(index, path)
        return writer, self._split

    def tick(self, now: float | None = None) -> None:
        """Write the pending chunk if it is older than ``chunk_period_s`` (call it from a timer)."""
        if self._writer is not None:
            self._writer.flush_if_due(now)

    def write(
        self,
        topic: str,
        msgtype: str,
        cdr: bytes | memoryview,
        t_ns: int,
        offered_qos: Sequence[Qos] = (),
        sequence: int = 0,
    ) -> None:
        """Append one message (its CDR bytes as received) at receive time ``t_ns``.

        ``sequence``: its publication sequence number (0: unknown), stored as MCAP's Message.sequence.
        """
        if self._closed:
            raise BagError(f"{self.directory}: recorder is closed")
        if self._writer is None or self._split is None:
            writer, split = self._open_split()
        else:
            writer, split = self._writer, self._split
        known = writer.msgtype(topic)
        if known is None:
            writer.add_connection(topic, msgtype, offered_qos)
        elif known != msgtype:
            raise BagError(f"{topic}: type changed from {known} to {msgtype} while recording")
        data = bytes(cdr)
        layout = self._layouts.match(topic, data)  # the layout of a message rosbags read: readable as it is
        if layout is None:
            data, decoded, reencoded = make_rosbags_readable(data, msgtype, topic)
            if reencoded:
                self.counters.reencoded[topic] = self.counters.reencoded.get(topic, 0) + 1
            else:
                self._layouts.learn(topic, msgtype, decoded, data)
        t_ns = max(int(t_ns), self._last_t_ns + 1)
        self._last_t_ns = t_ns
        writer.write(topic, t_ns, data, sequence)
        split.messages[topic] = split.messages.get(topic, 0) + 1
        self.counters.messages[topic] = self.counters.messages.get(topic, 0) + 1
        split.payload_bytes += len(data)
        closed: list[str] = []
        if msgtype == STEP_TYPE:
            kind = self._episode_topics.get(topic)
            if kind is None:
                kind = self._episode_topics[topic] = (is_step_topic(topic), is_step_batch_topic(topic))
            step, step_batch = kind
            if step:
                if layout.closes_episode(data) if layout is not None else closes_episode(decoded):
                    closed.append(sim_id_from_topic(topic) or "?")
            elif step_batch:
                closed = layout.batch_closed_episodes(data) if layout is not None else batch_closed_episodes(decoded)
        for sim_id in closed:
            split.episodes[sim_id] = split.episodes.get(sim_id, 0) + 1
            self.counters.episodes[sim_id] = self.counters.episodes.get(sim_id, 0) + 1
        if self._split_is_full(split):
            self._close_split()
        elif known is None:
            writer.flush()  # the chunk holding a channel definition stays small: a damaged one loses little
        else:
            writer.flush_if_due()

    def _split_is_full(self, split: SplitState) -> bool:
        policy = self.policy
        return (policy.max_episodes is not None and split.episode_count >= policy.max_episodes) or (
            policy.max_bytes is not None and split.payload_bytes >= policy.max_bytes
        )

    def _close_split(self) -> None:
        writer, split = self._writer, self._split
        self._writer, self._split = None, None
        if writer is None or split is None:
            return
        writer.close(
            {
                "pher.split_index": str(split.index),
                "pher.episodes": ",".join(f"{k}={v}" for k, v in sorted(split.episodes.items())),
            }
        )
        write_checksums(split.path)
        self.counters.splits_closed += 1
        if self.on_split_closed is not None:
            self.on_split_closed(split)

    def close(self) -> None:
        """Close the open split (writing its metadata); idempotent."""
        if not self._closed:
            self._close_split()
            self._closed = True


def file_checksum(path: Path) -> tuple[int, int]:
    """``(size in bytes, zlib CRC32)`` of a file, read in 1 MiB blocks."""
    crc = 0
    size = 0
    with path.open("rb") as handle:
        while block := handle.read(1 << 20):
            crc = zlib.crc32(block, crc)
            size += len(block)
    return size, crc


def write_checksums(split: Path) -> None:
    """Record size and CRC32 of the split's storage files in :data:`CHECKSUM_FILE` (tmp + rename)."""
    entries = {}
    for file in sorted(split.glob("*.mcap")):
        size, crc = file_checksum(file)
        entries[file.name] = {"bytes": size, "crc32": crc}
    tmp = split / f"{CHECKSUM_FILE}.tmp"
    tmp.write_text(yaml.safe_dump({"format": "pher_checksums", "version": 1, "files": entries}, sort_keys=True))
    tmp.replace(split / CHECKSUM_FILE)


def closes_episode(message: Any) -> bool:
    """Whether a step record (a rosbags ``Float64MultiArray``) has ``terminated`` or ``truncated`` set.

    Reads the two labelled segments only (a few µs, where a full :meth:`StepRecord.from_msg` costs ~0.4 ms);
    it counts episodes for splitting and never validates: the learner's assembly does that on reading.
    """
    data = message.data
    return any(data[stride] == 1.0 for stride in episode_end_strides(message.layout.dim, len(data)))


def batch_closed_episodes(message: Any) -> list[str]:
    """The sim id of each record of a step batch (a rosbags ``Float64MultiArray``) that has ``terminated`` or
    ``truncated`` set, in order: a sim that closed two episodes in the batch is named twice.

    Reads those segments only, as :func:`closes_episode` does: the sims are the labels' prefixes (a label without
    a valid sim id counts for none), nothing else is validated (see
    :func:`~pher_msgs_py.bag.known_layouts.batch_episode_end_strides`)."""
    data = message.data
    return [
        sim_id
        for sim_id, strides in batch_episode_end_strides(message.layout.dim, len(data))
        if any(data[stride] == 1.0 for stride in strides)
    ]
